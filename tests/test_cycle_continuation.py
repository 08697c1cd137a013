"""Periodic-orbit continuation through a fold: the subcritical Hopf normal form with
a quintic term, whose cycles and their fold are known in closed form."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp


def test_subcritical_branch_turns_at_the_fold_and_gains_stability():
    # zeta' = zeta (i + mu + |zeta|^2 - |zeta|^4): cycles |zeta|^2 = (1 -+ sqrt(1 + 4 mu))/2,
    # the small one unstable (born subcritically at mu = 0), the large one stable; they
    # meet at the fold mu = -1/4, |zeta|^2 = 1/2, where a real multiplier passes +1.
    def f(t, z, mu):
        x, y = z
        r2 = x * x + y * y
        g = mu + r2 - r2 * r2
        return jnp.stack([g * x - y, x + g * y])

    mu0 = -0.1
    small = (1 - np.sqrt(1 + 4 * mu0)) / 2
    orbit = jp.periodic_orbit(f, jnp.array([np.sqrt(small), 0.0]), 2 * np.pi, mu0, section=1)
    assert jp.RESULTS.successful == orbit.result
    problem, branch = jp.continue_periodic_orbits(f, orbit, mu0, section=1, ds=0.02,
                                                  p_min=-0.4, p_max=0.3, direction=-1)
    assert jp.RESULTS.left_parameter_range == branch.result
    mu, r2 = branch.parameter, branch.states[:, 0] ** 2
    root = np.sqrt(np.maximum(1 + 4 * mu, 0.0))
    on_small = np.abs(r2 - (1 - root) / 2) < 1e-8
    on_large = np.abs(r2 - (1 + root) / 2) < 1e-8
    assert np.all(on_small | on_large) and on_small[0] and on_large[-1]
    np.testing.assert_allclose(branch.states[:, -1], 2 * np.pi, rtol=1e-9)  # period
    small_only, large_only = on_small & ~on_large, on_large & ~on_small
    assert np.all(branch.real_unstable[small_only] == 1) and np.all(branch.stable[large_only])
    assert small_only.sum() >= 3 and large_only.sum() >= 3
    names = {e.name: e.parameter for e in branch.events}
    assert set(names) == {"fold", "branch_point"}
    np.testing.assert_allclose([names["fold"], names["branch_point"]], -0.25, atol=1e-8)
    fold = [e for e in branch.events if e.name == "fold"][0]
    np.testing.assert_allclose(fold.state[0] ** 2, 0.5, atol=1e-7)
    # Multipliers: the radial one is exp(T dg/d(r^2) 2 r^2) on the circle of radius r.
    i = int(np.argmin(np.where(large_only, np.abs(mu + 0.15), np.inf)))
    (m,) = problem.multipliers(branch.states[i], mu[i])
    s = r2[i]
    np.testing.assert_allclose(m.real, np.exp(2 * np.pi * 2 * s * (1 - 2 * s)), rtol=1e-6)
    full = problem.orbit(branch.states[i], mu[i])
    assert jp.RESULTS.successful == full.result and bool(full.stable)


def test_a_start_that_is_not_an_orbit_is_refused():
    # An equilibrium solves the shooting equations for every period (spurious_root):
    # continuing it would give a zero-amplitude "branch" of equilibria.
    def vdp(t, z, mu):
        x, y = z
        return jnp.stack([y, mu * (1 - x * x) * y - x])

    eq = jp.periodic_orbit(vdp, [1e-12, 0.0], 6.0, 1.0, section=1)
    assert jp.RESULTS.spurious_root == eq.result
    with pytest.raises(ValueError, match="equilibrium"):
        jp.continue_periodic_orbits(vdp, eq, 1.0, section=1, ds=0.02, p_min=0.5, p_max=1.5)
    failed = jp.periodic_orbit(vdp, [1.0, 0.0], 3.0, 1.0, section=1, max_steps=1)
    with pytest.raises(ValueError, match="max_steps_reached"):
        jp.continue_periodic_orbits(vdp, failed, 1.0, section=1, ds=0.02, p_min=0.5,
                                    p_max=1.5)
