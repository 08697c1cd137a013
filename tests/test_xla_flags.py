"""The XLA flags jaxplate sets at import (`jaxplate._xla_flags`)."""

import math
import os
import subprocess
import sys

from jaxplate._xla_flags import (
    KNOWN_FAULTS,
    SCHEDULER_FLAG,
    SCHEDULER_FLAG_JAXLIB,
    SPLIT_FLAG,
    jaxlib_version,
    with_flag,
)

# Four Cholesky factors in one program, run 400 times: on jaxlib 0.10.1 and 0.10.2
# with two CPUs this stopped for good after 100-200 runs (every thread waiting),
# unless XLA's concurrency-optimised scheduler is off.
_SEVERAL_LAPACK_CALLS = """
import jaxplate  # sets XLA_FLAGS before JAX's backend starts
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
a = np.random.default_rng(0).standard_normal((101, 4, 32, 32))
a = a @ a.transpose(0, 1, 3, 2) + 32 * np.eye(32)
f = jax.jit(lambda a: jnp.concatenate(
    [jnp.linalg.cholesky(a[:, k]).reshape(101, -1) for k in range(4)], 1))
for _ in range(400):
    jax.block_until_ready(f(a))
print("done")
"""


def test_the_scheduler_flag_is_added_only_where_checked():
    assert with_flag("", SCHEDULER_FLAG, SCHEDULER_FLAG_JAXLIB, (0, 10, 2)) == SCHEDULER_FLAG
    assert with_flag("--xla_foo=1", SCHEDULER_FLAG, SCHEDULER_FLAG_JAXLIB, (0, 10, 1)) == (
        f"--xla_foo=1 {SCHEDULER_FLAG}")
    mine = "--xla_cpu_enable_concurrency_optimized_scheduler=true"
    assert with_flag(mine, SCHEDULER_FLAG, SCHEDULER_FLAG_JAXLIB, (0, 10, 2)) == mine
    assert with_flag("", SCHEDULER_FLAG, SCHEDULER_FLAG_JAXLIB, (0, 9, 2)) == ""
    assert with_flag("", SCHEDULER_FLAG, SCHEDULER_FLAG_JAXLIB, (0, 11, 0)) == ""
    assert with_flag("", SCHEDULER_FLAG, SCHEDULER_FLAG_JAXLIB, None) == ""


def test_a_program_of_several_lapack_calls_runs_to_the_end():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", _SEVERAL_LAPACK_CALLS], env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("done")


def test_import_adds_every_known_fault_flag_and_jax_starts_with_them():
    # The flags reach XLA only if set before JAX's backend starts: at `import jaxplate`.
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    code = ("import os, jaxplate, jax, jax.numpy as jnp; "
            "print(float(jax.jit(lambda x: jnp.sin(x).sum())(jnp.ones(3)))); "
            "print(os.environ['XLA_FLAGS'])")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    value, flags = out.stdout.strip().splitlines()[-2:]
    assert abs(float(value) - 3 * math.sin(1.0)) < 1e-6
    jaxlib = jaxlib_version()
    expected = [flag for flag, (lo, hi) in KNOWN_FAULTS if lo <= jaxlib[:2] < hi]
    assert flags.split() == expected
    assert SPLIT_FLAG in [flag for flag, _ in KNOWN_FAULTS]
