"""Strict numerics for the whole suite: float64, no silent rank promotion."""

import os

# Small dense eigen-solves dominate the suite; OpenBLAS threads only contend on a
# 2-core machine (measured: 8-mode eigvals 80x slower under load). Effective when
# set before NumPy loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# The command line turns on JAX's persistent compilation cache; the suite's
# in-process CLI calls stay hermetic (tests/test_cache.py runs it in subprocesses).
os.environ.setdefault("JAXPLATE_NO_CACHE", "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
