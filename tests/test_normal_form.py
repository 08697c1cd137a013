"""The Hopf normal form (first Lyapunov coefficient, amplitude law) against closed
forms; its invariance under a near-identity change of coordinates checks the
quadratic terms."""

import jax
import jax.numpy as jnp
import numpy as np

import jaxplate as jp


def normal_form(z, mu, a=-0.7, b=0.3):
    # r' = mu r + a r^3, theta' = 1 + b r^2: the cycle r = sqrt(-mu / a) for mu a < 0.
    x, y = z
    r2 = x * x + y * y
    return jnp.stack([mu * x - y + (a * x - b * y) * r2, x + mu * y + (b * x + a * y) * r2])


def van_der_pol(z, mu):
    # x'' - (mu - x^2) x' + x = 0: averaging gives the cycle x = 2 sqrt(mu) cos t.
    x, y = z
    return jnp.stack([y, (mu - x * x) * y - x])


def test_planar_normal_form_amplitude_and_verdict():
    nf = jp.first_lyapunov_coefficient(normal_form, 0.0, 2)
    assert nf.supercritical and abs(nf.omega - 1.0) < 1e-12
    np.testing.assert_allclose(nf.crossing_speed, 1.0, rtol=1e-12)
    mu = 0.02
    radius = 2 * nf.amplitude(mu) * np.max(np.abs(nf.q))  # x = 2 Re(w q_x)
    np.testing.assert_allclose(radius, np.sqrt(mu / 0.7), rtol=1e-12)
    sub = jp.first_lyapunov_coefficient(lambda z, m: normal_form(z, m, a=0.4), 0.0, 2)
    assert not sub.supercritical and np.isnan(sub.amplitude(mu))
    assert np.isfinite(sub.amplitude(-mu))


def test_van_der_pol_amplitude_two_sqrt_mu():
    nf = jp.first_lyapunov_coefficient(van_der_pol, 0.0, 2)
    assert nf.supercritical
    mu = 1e-3
    np.testing.assert_allclose(2 * nf.amplitude(mu) * abs(nf.q[0]), 2 * np.sqrt(mu),
                               rtol=1e-12)


def test_lyapunov_coefficient_is_invariant_under_a_quadratic_change_of_variables():
    # y = x + Q(x, x) maps the normal form to a field with quadratic terms (the
    # B(q, A^-1 B) and B(qbar, (2 i w - A)^-1 B) terms of c1 are then at work); the
    # first Lyapunov coefficient depends on the 3-jet only and must not change.
    def quad(x):
        return jnp.stack([0.8 * x[0] ** 2 - 0.5 * x[0] * x[1], 0.3 * x[1] ** 2 + 0.6 * x[0] ** 2])

    def transformed(y, mu):
        x = y
        for _ in range(6):  # x = phi^-1(y), exact to beyond third order at 0
            x = y - quad(x)
        jac = jnp.eye(2) + jnp.stack([jnp.stack([1.6 * x[0] - 0.5 * x[1], -0.5 * x[0]]),
                                      jnp.stack([1.2 * x[0], 0.6 * x[1]])])
        return jac @ normal_form(x, mu)

    base = jp.first_lyapunov_coefficient(normal_form, 0.0, 2)
    moved = jp.first_lyapunov_coefficient(transformed, 0.0, 2)
    np.testing.assert_allclose(moved.lyapunov, base.lyapunov, rtol=1e-10)
    # ... and the transformed field does have quadratic terms (not a vacuous check).
    hess = np.asarray(jax.hessian(lambda y: transformed(y, 0.0))(jnp.zeros(2)))
    assert np.abs(hess).max() > 0.5
