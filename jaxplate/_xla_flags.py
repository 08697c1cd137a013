"""XLA flags that jaxplate sets before JAX starts its CPU backend.

XLA reads `XLA_FLAGS` once, when the backend starts, and aborts the process on a flag
it does not know, so each flag is added only for the jaxlib releases it was checked
on, and only where `XLA_FLAGS` does not name it already.
"""

import importlib.util
import os
import pathlib
import re

#: jaxlib 0.10.1 and 0.10.2 on more than one CPU: a program with several LAPACK
#: calls (e.g. a Cholesky factor per block of modes, `stability_map` at 8 x 8 modes)
#: stops for good after some hundred runs, every thread waiting; with XLA's
#: concurrency-optimised scheduler off it runs to the end (jaxlib 0.9.2 does too).
SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler=false"
SCHEDULER_FLAG_JAXLIB = ((0, 10), (0, 11))
#: jaxlib 0.10.2, a program's code split for parallel code generation (XLA's
#: default): now and then, more often on a busy machine, a compilation fails with
#: `INTERNAL: Failed to materialize symbols: { (<xla_jit_dylib_6>, { multiply_add_fusion
#: }) }`, and the C++ exception that reports it crashes the process in the unwinder
#: (SIGSEGV in `_Unwind_Find_FDE`, read from a core dump). Built in one piece, it is not
#: seen (benchmarks/results/xla_faults.md).
SPLIT_FLAG = "--xla_cpu_parallel_codegen_split_count=1"
SPLIT_FLAG_JAXLIB = ((0, 10), (0, 11))
#: The flags `avoid_known_faults` adds, with the jaxlib releases each is checked on.
KNOWN_FAULTS = ((SCHEDULER_FLAG, SCHEDULER_FLAG_JAXLIB), (SPLIT_FLAG, SPLIT_FLAG_JAXLIB))


def jaxlib_version() -> tuple[int, ...] | None:
    """jaxlib's version from its `version.py`, read without importing it."""
    spec = importlib.util.find_spec("jaxlib")
    if spec is None or not spec.submodule_search_locations:
        return None
    try:
        text = (pathlib.Path(spec.submodule_search_locations[0]) / "version.py").read_text()
    except OSError:
        return None
    m = re.search(r'^_version\s*[:=][^"\']*["\'](\d+)\.(\d+)\.(\d+)', text, re.M)
    return tuple(int(x) for x in m.groups()) if m else None


#: jaxlib releases whose CPU compiler has the option `xla_cpu_use_fusion_emitters`
#: (an option XLA does not know fails every compilation).
FUSION_EMITTERS_JAXLIB = ((0, 5), (0, 11))


def quick_compile(jaxlib: tuple[int, ...] | None) -> dict:
    """XLA's options for small programs that run a few times, whose compilation costs
    far more than their runs: optimisation level 0 without the expensive LLVM passes
    (as `jax_disable_most_optimizations`) and, on `FUSION_EMITTERS_JAXLIB`, XLA's older
    CPU fusion emitters, which compile such programs several times faster."""
    options = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}
    lo, hi = FUSION_EMITTERS_JAXLIB
    if jaxlib is not None and lo <= jaxlib[:2] < hi:
        options["xla_cpu_use_fusion_emitters"] = False
    return options


#: `compiler_options` (of `jax.jit` or `_program_store.stored`) for small programs
#: that run a few times.
QUICK_COMPILE = quick_compile(jaxlib_version())


def with_flag(flags: str, flag: str, releases, jaxlib: tuple[int, ...] | None) -> str:
    """`flags` with `flag` added where `jaxlib` is in `releases` (`(lo, hi)`, as
    `(major, minor)`) and `flags` does not name it."""
    lo, hi = releases
    if jaxlib is None or not lo <= jaxlib[:2] < hi or flag.split("=")[0] in flags:
        return flags
    return f"{flags} {flag}".strip()


def avoid_known_faults() -> None:
    """Add the `KNOWN_FAULTS` flags to `XLA_FLAGS` (no effect once JAX's backend has
    started: then set them yourself before the first computation)."""
    flags, jaxlib = os.environ.get("XLA_FLAGS", ""), jaxlib_version()
    for flag, releases in KNOWN_FAULTS:
        flags = with_flag(flags, flag, releases, jaxlib)
    os.environ["XLA_FLAGS"] = flags
