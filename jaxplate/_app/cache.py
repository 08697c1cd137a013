"""JAX's persistent compilation cache for the command line.

Most of a first `jaxplate run` is XLA compilation of the same programs every
time; the persistent cache stores the compiled programs on disk, so a later
process loads them instead (`jax.config` options `jax_compilation_cache_dir`,
`jax_persistent_cache_min_compile_time_secs`,
`jax_persistent_cache_min_entry_size_bytes`; JAX docs, "Persistent compilation
cache").

The cache lives in `$XDG_CACHE_HOME/jaxplate` (default `~/.cache/jaxplate`), is on
by default, and is off with `JAXPLATE_NO_CACHE=1`. Beside it, in its `programs/`
folder, jaxplate's own store of compiled programs (`jaxplate._program_store`)
saves the tracing and lowering that JAX's cache still does in every process
(off alone with `JAXPLATE_NO_PROGRAM_STORE=1`).
"""

import contextlib
import os
import pathlib
import warnings

_ENABLED: pathlib.Path | None = None


def cache_dir() -> pathlib.Path:
    """`$XDG_CACHE_HOME/jaxplate`, or `~/.cache/jaxplate` when it is unset or empty."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "jaxplate"


def _flag(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() not in ("", "0", "false", "no")


def _disabled() -> bool:
    return _flag("JAXPLATE_NO_CACHE")


def enable_compilation_cache() -> pathlib.Path | None:
    """Turn on JAX's persistent compilation cache in `cache_dir()`.

    The command line calls it; in a notebook or script, `jaxplate.enable_compilation_cache()`
    (after `jax_enable_x64`, before the first computation) keeps the compiled programs
    across kernel restarts in the same way.

    Idempotent (a second call returns the same directory and changes nothing).
    Every compiled program is cached, however quick its compilation: the job
    compiles hundreds of small programs, and together they are most of its time.
    Also turns on `jaxplate._program_store` in `cache_dir() / "programs"`, unless
    `JAXPLATE_NO_PROGRAM_STORE=1`.

    **Returns:** the cache directory, or None when the cache is off
    (`JAXPLATE_NO_CACHE=1`) or the directory cannot be created or written (then a
    `UserWarning` says so and the job runs without the cache).
    """
    global _ENABLED
    if _ENABLED is not None:
        return _ENABLED
    if _disabled():
        return None
    path = cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        warnings.warn(
            f"jaxplate: the compilation cache directory {path} is not writable ({e}); "
            "running without the cache (every run compiles from scratch). Set "
            "XDG_CACHE_HOME to a writable directory, or JAXPLATE_NO_CACHE=1 to silence "
            "this.",
            stacklevel=2,
        )
        return None
    import jax

    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    if not _flag("JAXPLATE_NO_PROGRAM_STORE"):
        from .. import _program_store

        try:
            _program_store.enable(path / "programs")
        except OSError as e:  # JAX's cache alone still works
            warnings.warn(f"jaxplate: the program store in {path / 'programs'} is not "
                          f"usable ({e}); every run traces its programs again.",
                          stacklevel=2)
    _ENABLED = path
    return path


def _full_optimization() -> bool:
    return _flag("JAXPLATE_FULL_OPTIMIZATION")


@contextlib.contextmanager
def light_compilation(enabled: bool = True):
    """Inside the block XLA compiles with most of its optimisation off (JAX's
    `jax_disable_most_optimizations`: backend optimisation level 0, no expensive
    LLVM passes), unless `enabled` is False or `JAXPLATE_FULL_OPTIMIZATION=1`.

    For jobs whose time is compiling many programs that each run a few times (the
    default job: 12.7 -> 10.0 s cold on 2 cores, identical summary;
    `benchmarks/results/default_job.md`), not for jobs that run the same programs many times (the
    bifurcation diagram's shooting runs 2x slower unoptimised, and sweeps and
    optimisation loops likewise). The setting is part of each program's cache key,
    so both kinds of program live side by side in the persistent cache. The
    previous setting is restored on exit.
    """
    import jax

    previous = bool(jax.config.read("jax_disable_most_optimizations"))
    light = enabled and not _full_optimization()
    jax.config.update("jax_disable_most_optimizations", light or previous)
    try:
        yield light
    finally:
        jax.config.update("jax_disable_most_optimizations", previous)


__all__ = ["cache_dir", "enable_compilation_cache", "light_compilation"]
