"""Sensitivities of a self-sustained vibration (implicit differentiation of the
shooting equations) against central finite differences."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp


@pytest.fixture(scope="module")
def panel_cycle():
    design = jp.Design(plate=jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0),
                       fluid=jp.PistonTheory(mach=2.0, rho=0.54))
    rom = jp.build(design, 2, nonlinear=True)
    # 10 % past the Hopf point in lambda (V_H = 252.011 m/s; tests/test_hopf_manifold).
    cycle = jp.limit_cycle(rom, 252.01065 * np.sqrt(1.1), rtol=1e-11, atol=1e-13)
    assert jp.RESULTS.successful == cycle.result and bool(cycle.stable)
    f = jp.limit_cycle_function(cycle, design, 2)
    grads = {key: jax.grad(lambda d, key=key: f(d)[key])(design)
             for key in ("amplitude", "period")}
    return design, cycle, f, grads


def test_function_reproduces_the_cycle(panel_cycle):
    design, cycle, f, _ = panel_cycle
    out = f(design)
    np.testing.assert_allclose(float(out["period"]), float(cycle.period), rtol=1e-9)
    n = cycle.orbit.initial_state.size // 2
    z0 = np.asarray(cycle.orbit.initial_state)
    np.testing.assert_allclose(float(out["amplitude"]), np.abs(z0[:n]).max() * 1e-3,
                               rtol=1e-9)


@pytest.mark.parametrize("name", ["h", "E", "a", "fluid_rho"])
def test_gradients_match_finite_differences(panel_cycle, name):
    design, _, f, grads = panel_cycle
    get = {"h": lambda d: d.plate.h, "E": lambda d: d.plate.E, "a": lambda d: d.plate.a,
           "fluid_rho": lambda d: d.fluid.rho}[name]
    x0 = float(get(design))
    dx = 1e-4 * x0

    def at(s):
        return f(eqx.tree_at(get, design, jnp.asarray(x0 + s * dx)))

    values = {s: at(s) for s in (-2, -1, 1, 2)}
    for key in ("amplitude", "period"):
        # Fourth-order central difference (the truncation error is ~1e-15 here).
        fd = (-values[2][key] + 8 * values[1][key] - 8 * values[-1][key]
              + values[-2][key]) / (12 * dx)
        np.testing.assert_allclose(float(get(grads[key])), float(fd), rtol=1e-6)


def test_bad_inputs(panel_cycle):
    design, cycle, _, _ = panel_cycle
    with pytest.raises(ValueError, match="LimitCycle"):
        jp.limit_cycle_function(cycle.orbit, design, 2)
    with pytest.raises(ValueError, match="Design"):
        jp.limit_cycle_function(cycle, design.plate, 2)
