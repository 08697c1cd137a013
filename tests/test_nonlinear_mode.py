"""The seed's nonlinear mode (Shaw-Pierre, graph style, cubic order): invariance of
its linear part (eq. 25), invariance residual falling like the first neglected
order, and the reduced dynamics' Hopf normal form equal to the full model's."""

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import piston_panel

import jaxplate as jp


@pytest.fixture(scope="module")
def panel():
    _, rom, hopf = piston_panel()
    return rom, hopf, jp.nonlinear_mode(rom, float(hopf.speed))


def test_linear_part_spans_the_critical_eigenspace(panel):
    rom, hopf, mode = panel
    n, k = rom.size, mode.master
    gamma = np.asarray(rom.first_order_matrix(float(hopf.speed)))
    # Embedding of the master plane: z = P (u, v); invariance: Gamma P = P R for the
    # master rows' 2 x 2 dynamics R (eq. 25 puts the slaves on the eigenplane).
    emb = np.asarray(jnp.stack([mode.state(1.0, 0.0, 0 * mode.cubic),
                                mode.state(0.0, 1.0, 0 * mode.cubic)], axis=1))
    r = (gamma @ emb)[[k, n + k]]
    np.testing.assert_allclose(gamma @ emb, emb @ r, atol=1e-10 * np.abs(gamma).max())
    assert abs(np.linalg.eigvals(r)[0].real) < 1e-8  # the crossing pair


def test_invariance_residual_falls_like_the_fifth_power(panel):
    _, _, mode = panel
    eps = np.array([1e-2, 2e-2, 4e-2])

    def residual(cubic):
        return np.array([float(jnp.linalg.norm(mode.invariance_residual(e, 0.3 * e, cubic)))
                         for e in eps])

    with_cubic = np.polyfit(np.log(eps), np.log(residual(None)), 1)[0]
    linear_only = np.polyfit(np.log(eps), np.log(residual(0 * mode.cubic)), 1)[0]
    assert abs(with_cubic - 5) < 0.1 and abs(linear_only - 3) < 0.1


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
    with pytest.raises(ValueError, match="order"):
        jp.nonlinear_mode(rom, float(hopf.speed), order=5)
