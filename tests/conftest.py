"""Strict numerics for the whole suite: float64, no silent rank promotion."""

import os
import subprocess
import sys

# Small dense eigen-solves dominate the suite; OpenBLAS threads only contend on a
# 2-core machine (measured: 8-mode eigvals 80x slower under load). Effective when
# set before NumPy loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# The command line turns on JAX's persistent compilation cache; the suite's
# in-process CLI calls stay hermetic (tests/test_cache.py runs it in subprocesses).
os.environ.setdefault("JAXPLATE_NO_CACHE", "1")


def _older_cpu_emitters() -> None:
    """XLA's older CPU fusion emitters, where this jaxlib has them: XLA compiles them
    faster, and the suite is compile-bound. An XLA_FLAGS entry this XLA does not know
    aborts the process, hence the probe in a child process (once: the xdist workers
    inherit the variable). `JAXPLATE_TEST_DEFAULT_EMITTERS=1` keeps the default ones
    (`.ci/run` runs the `default_compilation` tests so)."""
    flag = "--xla_cpu_use_fusion_emitters=false"
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" in flags or os.environ.get(
            "JAXPLATE_TEST_DEFAULT_EMITTERS", "").strip() not in ("", "0"):
        return
    probe = subprocess.run([sys.executable, "-c", "import jax; jax.devices()"],
                           env={**os.environ, "XLA_FLAGS": f"{flags} {flag}".strip()},
                           capture_output=True, timeout=300)
    if probe.returncode == 0:
        os.environ["XLA_FLAGS"] = f"{flags} {flag}".strip()


_older_cpu_emitters()

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
# The suite is compile-bound (hundreds of programs, each run a few times), like the
# command line's compile-bound jobs: compile as they do, with XLA's optimisation
# mostly off (501 tests: 5:27 with `-n 2` on two quiet cores, older emitters). The
# values agree with fully optimised programs to round-off
# (tests/test_run_parallel.py compares them); JAXPLATE_FULL_OPTIMIZATION=1 runs the
# suite fully optimised.
if os.environ.get("JAXPLATE_FULL_OPTIMIZATION", "").strip().lower() in ("", "0", "false", "no"):
    jax.config.update("jax_disable_most_optimizations", True)


@pytest.fixture
def figures(monkeypatch):
    """The figures the plotting functions save, kept open (drawn) for inspection."""
    import matplotlib.pyplot as plt

    kept = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    yield kept
    for fig in kept:
        close(fig)
