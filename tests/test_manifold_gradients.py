"""Gradients of the cycle the nonlinear mode predicts (`manifold_amplitude_function`)
against central finite differences of its values over every `Design` leaf, and
against the exact cycle's (`limit_cycle_function`) near the onset."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp

DESIGN = jp.Design(plate=jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0),
                   fluid=jp.PistonTheory(mach=2.0, rho=0.54))
RATIO = 1.05  # lambda / lambda_cr at the design: the manifold within 1e-4 of the exact
NAMES = [jax.tree_util.keystr(k) for k, _ in jax.tree_util.tree_leaves_with_path(
    eqx.filter(DESIGN, eqx.is_inexact_array))]  # every float leaf, in tree order
KEYS = ("amplitude", "period")


def _leaf(design, i, value=None):
    dyn, static = eqx.partition(design, eqx.is_inexact_array)
    leaves, tree = jax.tree.flatten(dyn)
    if value is None:
        return float(leaves[i])
    leaves[i] = jnp.asarray(value)
    return eqx.combine(jax.tree.unflatten(tree, leaves), static)


@pytest.fixture(scope="module")
def predicted():
    rom = jp.build(DESIGN, 2, nonlinear=True)
    hopf = jp.solve_critical_point(jp.build(DESIGN, 2), "hopf", 252.0,
                                   1.9039 * float(rom.time_scale))
    manifold = jp.hopf_manifold(rom, hopf, order=3)
    speed = manifold.speed * np.sqrt(RATIO)
    f = jp.manifold_amplitude_function(manifold, DESIGN, 2, speed)
    grads = {key: jax.grad(lambda d, key=key: f(d)[key])(DESIGN) for key in KEYS}
    return rom, manifold, speed, f, grads


def test_values_are_the_manifolds_prediction(predicted):
    rom, manifold, _, f, _ = predicted
    out = f(DESIGN)
    lam = RATIO * manifold.lambda_cr
    np.testing.assert_allclose(float(out["period"]), 2 * np.pi / manifold.frequency(lam),
                               rtol=1e-10)
    # The largest |q_k| over 4096 samples of the predicted cycle: below the extremum
    # by at most (pi / 4096)^2 / 2 ~ 3e-7 of it.
    q = np.abs(manifold.states(lam, num=4096)[:, :rom.size]).max(axis=0) * 1e-3
    assert q.max() <= float(out["amplitude"]) <= q.max() * (1 + 1e-6)


@pytest.mark.parametrize("i", range(len(NAMES)), ids=NAMES)
def test_gradients_match_finite_differences(predicted, i):
    _, _, _, f, grads = predicted
    x0 = _leaf(DESIGN, i)
    # Fourth-order central differences, step 1e-4 of the value (a Richardson check:
    # second-order ones of steps 2e-4 and 1e-4 differ by up to 1.2e-5 of the
    # derivative, so the fourth-order truncation error is ~1e-10; the values'
    # noise, ~1e-12 of them, adds ~1e-8).
    dx = 1e-4 * x0
    at = {s: f(_leaf(DESIGN, i, x0 + s * dx)) for s in (-2, -1, 1, 2)}
    for key in KEYS:
        fd = (-float(at[2][key]) + 8 * float(at[1][key]) - 8 * float(at[-1][key])
              + float(at[-2][key])) / (12 * dx)
        g = float(jax.tree.leaves(eqx.filter(grads[key], eqx.is_inexact_array))[i])
        np.testing.assert_allclose(g, fd, rtol=1e-6, err_msg=f"{key}, d/d{NAMES[i]}")


def test_gradient_matches_the_exact_cycles(predicted):
    # The exact cycle's amplitude (shooting) at the same speed: the same quantity,
    # the extremum of the dominant modal amplitude.
    rom, manifold, speed, f, grads = predicted
    cycle = jp.limit_cycle(rom, speed, rtol=1e-11, atol=1e-13,
                           guess=manifold.cycle_guess(RATIO * manifold.lambda_cr))
    exact = jp.limit_cycle_function(cycle, DESIGN, 2)
    a_m, a_e = float(f(DESIGN)["amplitude"]), float(exact(DESIGN)["amplitude"])
    error = a_m / a_e - 1
    assert abs(error) < 1e-3  # the manifold within 0.1 % here (measured: -4.5e-5)
    g_e = jax.grad(lambda d: exact(d)["amplitude"])(DESIGN)
    p = np.array([_leaf(DESIGN, i) for i in range(len(NAMES))])
    el_m = np.array(jax.tree.leaves(eqx.filter(grads["amplitude"], eqx.is_inexact_array))
                    ) * p / a_m
    el_e = np.array(jax.tree.leaves(eqx.filter(g_e, eqx.is_inexact_array))) * p / a_e
    # Elasticities agree to the manifold's own accuracy: its error `e ~ mu^((order -
    # 1) / 2)` of order 3 has `d e / d ln p ~ 2 e d ln A / d ln p` through `mu`
    # (`A ~ sqrt(mu)`), plus `~e` through the rest of the design; twice that bound.
    np.testing.assert_array_less(np.abs(el_m - el_e), 2 * abs(error) * (2 * np.abs(el_e) + 1))


def test_bad_inputs(predicted):
    rom, manifold, speed, _, _ = predicted
    with pytest.raises(ValueError, match="HopfManifold"):
        jp.manifold_amplitude_function(rom, DESIGN, 2, speed)
    with pytest.raises(ValueError, match="Design"):
        jp.manifold_amplitude_function(manifold, DESIGN.plate, 2, speed)
    with pytest.raises(ValueError, match="past the Hopf speed"):
        jp.manifold_amplitude_function(manifold, DESIGN, 2, 0.9 * manifold.speed)
