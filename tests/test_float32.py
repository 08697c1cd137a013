"""What float32 gives against float64 on the seed plate (Ns = 4, N1 = 16, water).

The float32 numbers come from a fresh process with `jax_enable_x64` off (this
suite runs in float64); the float64 ones from this process. The bounds are about
4x the errors measured on the seed (benchmarks/results/float32.md), so a change
that loses precision in float32 fails here, and the lower bound on the kernel
error checks that the other process really computed in float32.
"""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import jaxplate as jp

NS, N1 = 4, 16
V_MAX = 811.9891  # the default job's range: twice the first divergence speed

SCRIPT = textwrap.dedent(
    f"""
    import json, warnings
    import jax
    assert not jax.config.jax_enable_x64
    import numpy as np
    import jaxplate as jp
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes={N1}), {NS})
    A = jp.hypersingular_matrix(0.5, 0.5, {N1})
    smap = jp.stability_map(model, {V_MAX})
    cps = jp.critical_points(model, stability=smap)
    print(json.dumps({{
        "warned": any("float32" in str(w.message) for w in caught),
        "dtypes": [str(A.dtype), str(model.mass.dtype)],
        "A": np.asarray(A, dtype=float).tolist(),
        "wet": np.asarray(model.natural_frequencies(), dtype=float).tolist(),
        "divergence": np.asarray(model.divergence_speeds(), dtype=float).tolist(),
        "transitions": [[t.kind, float(t.speed)] for t in smap.transitions],
        "newton": [[p.kind, float(p.speed), bool(p.converged), p.status]
                   for _, p in cps if p is not None],
    }}))
    """
)


@pytest.fixture(scope="module")
def float32():
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.splitlines()[-1])


@pytest.fixture(scope="module")
def float64():
    model = jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes=N1), NS)
    smap = jp.stability_map(model, V_MAX)
    return model, smap


def test_float32_is_float32_and_says_so(float32):
    assert float32["dtypes"] == ["float32", "float32"]
    assert float32["warned"]


def test_kernel_entries_in_float32(float32):
    A64 = np.asarray(jp.hypersingular_matrix(0.5, 0.5, N1))
    err = np.abs(np.array(float32["A"]) - A64).max() / np.abs(A64).max()
    # Measured 1.3e-6 of the largest entry (~20 float32 ulps: sums over ~4000
    # quadrature points); far above float64 round-off, so really float32.
    assert 1e-8 < err < 5e-6


def test_wet_frequencies_in_float32(float32, float64):
    model, _ = float64
    w64 = np.asarray(model.natural_frequencies())
    err = np.abs(np.array(float32["wet"]) / w64 - 1).max()
    assert err < 1e-5  # measured 2.1e-6 (all 16 wet frequencies)


def test_critical_speeds_in_float32(float32, float64):
    model, smap = float64
    d64 = np.asarray(model.divergence_speeds())[:2]
    d32 = np.array(float32["divergence"])[:2]
    # Exact (symmetric eigenproblem) divergence and restabilisation speeds:
    # measured 4.9e-8 and 2.3e-7.
    assert np.abs(d32 / d64 - 1).max() < 1e-6
    # The stability map solves the float32 matrices' spectrum in float64 on the
    # host: the same transitions, each within 1e-6 (flutter measured 2.2e-7).
    kinds64 = [t.kind for t in smap.transitions]
    assert [k for k, _ in float32["transitions"]] == kinds64
    for (_, v32), t in zip(float32["transitions"], smap.transitions):
        assert abs(v32 / t.speed - 1) < 1e-6
    # Newton's default tolerance (1e-13) is below float32 resolution: the points
    # are reported not converged (max_steps_reached), not passed off as converged,
    # and still lie within 1e-6 of the float64 speeds.
    assert float32["newton"], "no critical points in float32"
    for (kind, v32, converged, status), t in zip(float32["newton"], smap.transitions):
        assert not converged and "max_steps_reached" in status, (kind, status)
        assert abs(v32 / t.speed - 1) < 1e-6
