"""`minimize_cycle_amplitude` (`jaxplate._analyses.optimize`) on the smallest piston
panel of `tests/test_cycle_sensitivity.py` ((2, 1) modes, 10 % past the Hopf point in
lambda): one quasi-Newton step on the thickness lowers the limit-cycle amplitude, by
the amount its gradient predicts, and the gradient matches a central difference."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp
from jaxplate._solution import result_name


def test_cycle_amplitude_step_and_gradient():
    design = jp.Design(plate=jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0),
                       fluid=jp.PistonTheory(mach=2.0, rho=0.54))
    speed = 252.01065 * np.sqrt(1.1)
    cycle = jp.limit_cycle(jp.build(design, 2, nonlinear=True), speed, rtol=1e-11, atol=1e-13)
    assert jp.RESULTS.successful == cycle.result

    def design_fn(p):
        return eqx.tree_at(lambda d: d.plate.h, design, p["plate.h"])

    h0 = 1e-3
    r = jp.minimize_cycle_amplitude(
        design_fn, {"plate.h": jnp.asarray(h0)}, 2, speed=float(speed),
        bounds={"plate.h": (0.99e-3, 1.01e-3)}, fixed_mass=False, cycle=cycle, max_steps=2,
        progress=False)
    assert result_name(r.result) == "max_steps_reached" and r.num_evaluations == 2
    amplitude = np.asarray(r.history["amplitude"])
    h1 = r.history["params"][1]["plate.h"]
    # a thicker (stiffer) panel: the Hopf point moves up and the cycle shrinks
    assert h1 > h0 and amplitude[1] < amplitude[0]
    assert r.history["objective"] == pytest.approx(list(amplitude / amplitude[0]), rel=1e-12)

    f = jp.limit_cycle_function(cycle, design, 2)

    def amp(h):
        return jnp.abs(f(design_fn({"plate.h": h}))["amplitude"])

    grad = float(jax.grad(amp)(jnp.asarray(h0)))
    dh = 1e-4 * h0
    fd = (float(amp(jnp.asarray(h0 + dh))) - float(amp(jnp.asarray(h0 - dh)))) / (2 * dh)
    assert grad == pytest.approx(fd, rel=1e-6)
    # the step's decrease is the gradient's prediction to first order (|dh| = 1e-3 h0)
    assert amplitude[1] - amplitude[0] == pytest.approx(grad * (h1 - h0), rel=1e-2)
