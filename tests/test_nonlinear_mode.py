"""The seed's nonlinear mode (Shaw-Pierre, graph style, orders 3 to 7): invariance of
its linear part (eq. 25), invariance residual falling like the first neglected
order, the reduced dynamics' Hopf normal form equal to the full model's, and the
seed's method (the mode built at each speed) against the exact limit cycle."""

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import piston_panel

import jaxplate as jp


@pytest.fixture(scope="module")
def panel():
    _, rom, hopf = piston_panel()
    return rom, hopf, jp.nonlinear_mode(rom, float(hopf.speed), order=7)


def test_linear_part_spans_the_critical_eigenspace(panel):
    rom, hopf, mode = panel
    n, k = rom.size, mode.master
    gamma = np.asarray(rom.first_order_matrix(float(hopf.speed)))
    # Embedding of the master plane: z = P (u, v); invariance: Gamma P = P R for the
    # master rows' 2 x 2 dynamics R (eq. 25 puts the slaves on the eigenplane).
    zero = 0 * mode.coefficients
    emb = np.asarray(jnp.stack([mode.state(1.0, 0.0, zero), mode.state(0.0, 1.0, zero)],
                               axis=1))
    r = (gamma @ emb)[[k, n + k]]
    np.testing.assert_allclose(gamma @ emb, emb @ r, atol=1e-10 * np.abs(gamma).max())
    assert abs(np.linalg.eigvals(r)[0].real) < 1e-8  # the crossing pair


def test_invariance_residual_falls_like_the_first_neglected_order(panel):
    # Odd force, odd manifold: the truncation of order d leaves degree d + 2.
    _, _, mode = panel
    eps = np.array([1e-2, 2e-2, 4e-2])

    def slope(**kw):
        r = [float(jnp.linalg.norm(mode.invariance_residual(e, 0.3 * e, **kw))) for e in eps]
        return np.polyfit(np.log(eps), np.log(r), 1)[0]

    assert abs(slope(coefficients=0 * mode.coefficients) - 3) < 0.1
    for order in (3, 5, 7):
        assert abs(slope(order=order) - (order + 2)) < 0.1
    # The lower degrees do not depend on the order solved.
    low = jp.nonlinear_mode(mode.rom, float(mode.speed), order=3)
    np.testing.assert_allclose(mode.cubic, low.coefficients, rtol=1e-9,
                               atol=1e-12 * float(jnp.abs(low.coefficients).max()))
    for bad in (4, 1):
        with pytest.raises(ValueError, match="order"):
            jp.nonlinear_mode(mode.rom, float(mode.speed), order=bad)


def test_reduced_dynamics_has_the_full_models_amplitude_law(panel):
    # The centre-manifold reduction keeps the Hopf normal form: the master's cycle
    # amplitude near onset, 2 |w| |q_master|, is the same from the 2-D reduced
    # dynamics as from the full model.
    rom, hopf, mode = panel
    full = jp.hopf_verdict(rom, hopf).normal_form
    red = jp.first_lyapunov_coefficient(lambda w, s: mode.reduced_vector_field(0.0, w),
                                        0.0, 2)
    np.testing.assert_allclose(red.omega, full.omega, rtol=1e-10)
    delta = 1.0  # per unit of lambda past lambda_cr (both laws scale as sqrt)
    u_full = 2 * full.amplitude(delta) * abs(full.q[mode.master])
    u_red = 2 * np.sqrt(-full.crossing_speed * delta / red.c1.real) * abs(red.q[0])
    np.testing.assert_allclose(u_red, u_full, rtol=1e-8)


def test_seed_method_against_the_exact_cycle_near_onset(panel):
    # Built again at each speed (the seed's method): just past the onset the
    # seventh-order mode is within 1 % of the exact cycle and closer than the
    # cubic one, which carries the small divisor of the coalescing pair.
    rom, hopf, mode = panel
    lam_c = float(rom.linear.dynamic_pressure_parameter(float(hopf.speed)))
    lam = 1.001 * lam_c
    exact = jp.limit_cycle(rom, float(hopf.speed) * np.sqrt(1.001))
    assert jp.RESULTS.successful == exact.result
    err = {o: float(mode.max_deflection(lam, o)) / float(exact.max_deflection) - 1
           for o in (3, 7)}
    assert abs(err[7]) < 0.01 and abs(err[7]) < abs(err[3])
    np.testing.assert_allclose(mode.frequency([lam], 7)[0], float(exact.frequency), rtol=1e-3)
    est = mode.error_estimate(lam, 7)
    assert est["residual"] < mode.error_estimate(lam, 3)["residual"] and est["change"] < 0.1
    assert np.isnan(mode.max_deflection(0.99 * lam_c))  # no cycle below the onset
