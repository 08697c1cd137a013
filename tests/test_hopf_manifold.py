"""The nonlinear mode of a Hopf point by the parametrisation method over the master
pairs, unfolded in the flow parameter: exact normal forms, a centre manifold with a
closed-form cycle, the invariance residual's order, the one-pair case against the
Hopf normal form, and the two-pair manifold of the piston panel against exact
limit cycles."""

import math

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import AIR, ALU, piston_panel

import jaxplate as jp
from jaxplate._analyses.hopf_manifold import (
    _PREDICTION_STEP,
    _basis,
    basis_values,
    manifold_of,
    parametrise_hopf,
)
from jaxplate._physics.basis import deflection_grid


def test_planar_normal_form_to_fifth_order_is_recovered_exactly():
    # zeta' = zeta (i w + mu + (a + i c) |zeta|^2 + b |zeta|^4), zeta = x + i y. With
    # |q| = 1 (z = w q + conj(w q), zeta = sqrt(2) w): R_101 = 1, R_210 = 2 (a + i c),
    # R_320 = 4 b, and nothing else; the manifold is the plane itself.
    om, a, b, c = 1.3, -0.7, 0.25, 0.4

    def jac(mu):
        return jnp.array([[mu, -om], [om, mu]])

    def nonlinear(z):
        zeta = z[0] + 1j * z[1]
        r2 = z[0] ** 2 + z[1] ** 2
        f = zeta * ((a + 1j * c) * r2 + b * r2**2)
        return jnp.stack([f.real, f.imag])

    par = parametrise_hopf(jac, nonlinear, 0.0, 2, 7, degree=5, style="normal")
    r = {k: v[0] for k, v in par["R"].items()}  # the f = +1 master
    np.testing.assert_allclose(par["omega"], om, rtol=1e-14)
    np.testing.assert_allclose(r[(1, 0, 1)], 1.0, atol=1e-12)
    np.testing.assert_allclose(r[(2, 1, 0)], 2 * (a + 1j * c), atol=1e-12)
    np.testing.assert_allclose(r[(3, 2, 0)], 4 * b, atol=1e-12)
    others = [abs(v) for k, v in r.items() if k not in ((1, 0, 0), (1, 0, 1), (2, 1, 0),
                                                          (3, 2, 0))]
    assert max(others, default=0.0) < 1e-12
    beyond = [np.abs(w).max() for k, w in par["W"].items() if k[0] + k[1] + k[2] > 1]
    assert max(beyond, default=0.0) < 1e-12
    # The cycle: |zeta|^2 = s solves mu + a s + b s^2 = 0 (smallest positive root);
    # the rotating frame's multipliers: the phase (1) and exp(T d(growth)/d|zeta|).
    mode = manifold_of(par, 7, style="normal")
    mu = 0.05
    s = (-a - np.sqrt(a * a - 4 * b * mu)) / (2 * b)
    np.testing.assert_allclose(np.sqrt(2) * mode.amplitude(mu, 5), np.sqrt(s), rtol=1e-12)
    period = 2 * np.pi / (om + c * s)
    expected = np.exp(period * 2 * s * (a + 2 * b * s))
    np.testing.assert_allclose(np.sort(np.abs(mode.multipliers(mu, 5))), [expected, 1.0],
                               rtol=1e-9)
    with pytest.raises(ValueError, match="odd"):
        parametrise_hopf(jac, nonlinear, 0.0, 2, 4, degree=5)


def test_quadratic_centre_manifold_cycle_converges_order_by_order():
    # x' = mu x - w y - x u, y' = w x + mu y - y u, u' = -k u + x^2: a curved centre
    # manifold u = h(x, y) through quadratic terms. Against the exact cycle (shooting),
    # the time average of x^2 + y^2 (spectrally accurate from uniform samples) has an
    # error falling like mu^((order - 1) / 2) for the truncation of each order.
    om, kap = 1.0, 0.8

    def jac(mu):
        return jnp.array([[mu, -om, 0.0], [om, mu, 0.0], [0.0, 0.0, -kap]])

    def nonlinear(z):
        x, y, u = z
        return jnp.stack([-x * u, -y * u, x * x])

    def vector_field(t, z, mu):
        return jac(mu) @ z + nonlinear(z)

    mode = manifold_of(parametrise_hopf(jac, nonlinear, 0.0, 3, 7, degree=2), 7)
    errors = []
    for mu in (0.01, 0.02):
        states, period = mode.cycle_guess(mu)
        orbit = jp.periodic_orbit(vector_field, states[0], period, mu, section=1, rtol=1e-13,
                                  atol=1e-15, num_saves=129)
        assert jp.RESULTS.successful == orbit.result
        s = np.asarray(orbit.states)[:-1]
        exact = np.mean(s[:, 0] ** 2 + s[:, 1] ** 2)
        row = []
        for order in (3, 5, 7):
            m = mode.states(mu, order, num=128)
            row.append(abs(np.mean(m[:, 0] ** 2 + m[:, 1] ** 2) / exact - 1))
        errors.append(row)
    errors = np.array(errors)
    slopes = np.log(errors[1] / errors[0]) / np.log(2.0)
    np.testing.assert_allclose(slopes, [1.0, 2.0, 3.0], atol=0.15)
    assert np.all(np.diff(errors[0]) < 0) and errors[0, 0] < 0.01


@pytest.fixture(scope="module")
def panel():
    _, rom, hopf = piston_panel()
    return rom, hopf, jp.hopf_manifold(rom, hopf, order=7, masters=[], style="normal")


@pytest.fixture(scope="module")
def two_pair(panel):
    rom, hopf, _ = panel
    return jp.hopf_manifold(rom, hopf, order=7)


@pytest.fixture(scope="module")
def normal_pair(panel):
    rom, hopf, _ = panel
    return jp.hopf_manifold(rom, hopf, order=7, style="normal")


def _partner(rom, speed, omega):
    """The eigenvalue other than the critical one nearest `i omega` in frequency."""
    ev = np.linalg.eigvals(np.asarray(rom.first_order_matrix(speed)))
    ev = ev[(ev.imag > 0) & (np.abs(ev.real) > 1e-6)]
    return ev[np.argmin(np.abs(ev.imag - omega))]


def test_cubic_order_is_the_hopf_normal_form(panel):
    rom, hopf, mode = panel
    nf = jp.hopf_verdict(rom, hopf).normal_form
    np.testing.assert_allclose(mode.normal_form[(2, 1, 0)], nf.c1, rtol=1e-9)
    np.testing.assert_allclose(mode.normal_form[(1, 0, 1)].real, nf.crossing_speed, rtol=1e-9)
    lam = mode.lambda_cr * 1.003
    np.testing.assert_allclose(mode.amplitude(lam, 3), nf.amplitude(lam - mode.lambda_cr),
                               rtol=1e-10)
    # The monomials of a truncation: those of weighted order |m| + 2c up to it.
    order, keep = mode.terms(3)
    weight = mode.exponents @ np.array([1, 1, 2])
    assert order == 3 and np.all(weight[keep] <= 3) and np.all(weight[~keep] > 3)
    with pytest.raises(ValueError, match="odd"):
        mode.terms(4)
    # Higher orders as the one-pair parametrisation gave them before the masters grew.
    np.testing.assert_allclose(mode.normal_form[(4, 3, 0)][0],
                               -693.3406024234171 + 68.71480715537288j, rtol=1e-8)
    np.testing.assert_allclose(mode.normal_form[(1, 0, 3)][0].real, 2.976552386533237e-4,
                               rtol=1e-8)


def test_invariance_residual_falls_like_the_first_neglected_order(panel, normal_pair):
    # (a, lambda - lambda_cr) ~ (eps, eps^2): the residual of order K falls like
    # eps^(K + 2) (the force is odd, so the even order K + 1 has no terms).
    # The two-pair manifold's coefficients are smaller (no small divisor): its
    # residual meets rounding only at larger amplitudes.
    for mode, scales in ((panel[2], (0.003, 0.003, 0.006)), (normal_pair, (0.03, 0.1, 0.1))):
        direction = np.exp(0.3j) * np.linspace(1.0, 0.5, mode.pairs)
        for order, scale in zip((3, 5, 7), scales):
            eps = scale * np.array([1.0, 2.0, 4.0])
            res = [np.linalg.norm(mode.invariance_residual(e * direction,
                                                          mode.lambda_cr + 20 * e**2, order)[0])
                   for e in eps]
            slope = np.polyfit(np.log(eps), np.log(res), 1)[0]
            assert abs(slope - (order + 2)) < 0.15, (mode.pairs, order, res)


def test_orders_converge_to_the_exact_limit_cycle_near_onset(panel):
    # Master-mode amplitude at the turning point (exact: shooting on the full model).
    rom, hopf, mode = panel
    n = rom.size
    errors = []
    for f in (1.001, 1.002):
        lam = f * mode.lambda_cr
        cycle = jp.limit_cycle(rom, float(hopf.speed) * np.sqrt(f),
                               guess=mode.cycle_guess(lam), rtol=1e-12, atol=1e-14)
        assert jp.RESULTS.successful == cycle.result and bool(cycle.stable)
        z0 = np.asarray(cycle.orbit.initial_state)
        k = int(np.argmax(np.abs(z0[:n])))
        errors.append([np.abs(mode.states(lam, o, num=4096)[:, k]).max() / abs(z0[k]) - 1
                       for o in (3, 5, 7)])
        np.testing.assert_allclose(mode.frequency(lam, 7), float(cycle.frequency), rtol=1e-7)
    errors = np.abs(np.array(errors))
    assert np.all(errors[:, 2] < errors[:, 1]) and np.all(errors[:, 1] < errors[:, 0])
    assert errors[0, 2] < 1e-5
    # The cubic law's error is linear in lambda - lambda_cr, the quintic's quadratic.
    np.testing.assert_allclose(errors[1, 0] / errors[0, 0], 2.0, rtol=0.1)
    np.testing.assert_allclose(errors[1, 1] / errors[0, 1], 4.0, rtol=0.25)


def test_the_masters_are_the_coalescing_pairs(panel, two_pair):
    rom, hopf, _ = panel
    np.testing.assert_allclose(two_pair.eigenvalues[0], 1j * two_pair.omega, atol=1e-9)
    np.testing.assert_allclose(two_pair.eigenvalues[1],
                               _partner(rom, float(hopf.speed), two_pair.omega), rtol=1e-9)
    # With modal damping the pairs split in frequency; the choice still finds them.
    design = jp.Design(plate=ALU, fluid=AIR, damping_ratio=0.005)
    lin, rom_d = jp.build(design, 2), jp.build(design, 2, nonlinear=True)
    cps = jp.critical_points(lin, float(AIR.speed_for_lambda(ALU, 900.0)), num=41)
    hopf_d = [p for _, p in cps if p is not None and p.kind == "hopf"][0]
    mode = jp.hopf_manifold(rom_d, hopf_d, order=3)
    partner = _partner(rom_d, float(hopf_d.speed), mode.omega)
    assert abs(partner.imag - mode.omega) > 0.02 * mode.omega  # split
    assert mode.pairs == 2
    np.testing.assert_allclose(mode.eigenvalues[1], partner, rtol=1e-9)


def test_two_pair_manifold_holds_to_twice_the_onset(panel, two_pair):
    # Exact cycles (shooting from the manifold's guess). The one-pair manifold of
    # order 7 is off by tens of per cent from 1.05 lambda_cr (its unfolding
    # divides by the partner pair); the two-pair graph is within 0.2 % to
    # 2 lambda_cr, and its invariance residual along the cycle falls with the order.
    rom, hopf, one = panel
    for f in (1.1, 1.5, 2.0):
        lam = f * two_pair.lambda_cr
        cycle = jp.limit_cycle(rom, float(hopf.speed) * np.sqrt(f),
                               guess=two_pair.cycle_guess(lam))
        assert jp.RESULTS.successful == cycle.result
        exact = float(cycle.max_deflection)
        assert abs(float(two_pair.max_deflection(lam)) / exact - 1) < 2e-3
        np.testing.assert_allclose(two_pair.frequency(lam), float(cycle.frequency), rtol=1e-4)
        res = [two_pair.error_estimate(lam, o)["residual"] for o in (3, 5, 7)]
        assert res[2] < res[1] < res[0] < 5e-3, res
        pred = float(one.max_deflection(lam, 7))
        assert not np.isfinite(pred) or abs(pred / exact - 1) > 0.1


def test_error_estimate_marks_where_the_normal_form_stops(two_pair, normal_pair):
    # The complex normal form's amplitude series diverges at amplitudes of about
    # the thickness (about 1.2 lambda_cr here): its estimate says so, and its
    # error against the (accurate) graph agrees.
    for f, small in ((1.05, True), (1.5, False)):
        lam = f * normal_pair.lambda_cr
        est = normal_pair.error_estimate(lam)
        err = abs(float(normal_pair.max_deflection(lam)) / float(two_pair.max_deflection(lam))
                  - 1)
        if small:
            assert est["residual"] < 1e-3 and est["change"] < 5e-3 and err < 3e-3
        else:
            assert est["residual"] > 0.1 and err > 0.1


def test_predictions_do_not_depend_on_what_was_solved_before(panel, two_pair):
    # A prediction is a Newton solve of the cycle's collocation started from the
    # nearest lambda solved before (or, on a fresh manifold, from the relative
    # equilibrium): asked in another order, and on a fresh manifold, the answers
    # agree to the accuracy at which a prediction stops (about K s^2 after a last
    # step s = _PREDICTION_STEP, K near 5: `two_pair` has solved whatever the
    # module's other tests on this worker asked); the compiled largest deflection
    # agrees with the largest over the full states sampled finely (a separate
    # evaluation of W).
    rom, hopf, _ = panel
    fresh = jp.hopf_manifold(rom, hopf, order=7)
    lams = two_pair.lambda_cr * np.array([2.0, 1.001, 1.5, 1.2])
    a = {(lm, o): float(fresh.max_deflection(lm, o)) for lm in lams for o in (7, 3, 5)}
    b = {(lm, o): float(two_pair.max_deflection(lm, o)) for lm in lams[::-1] for o in (5, 3, 7)}
    for k, v in a.items():
        np.testing.assert_allclose(v, b[k], rtol=20 * _PREDICTION_STEP**2)
    grid = deflection_grid(rom.linear.modes)
    for lm in lams[[0, 2]]:
        z = fresh.states(lm, num=2048)
        direct = np.abs(z[:, :rom.size] @ grid.T).max() * float(rom.length)
        np.testing.assert_allclose(a[(lm, 7)], direct, rtol=3e-6)
        np.testing.assert_allclose(fresh.frequency(lm), two_pair.frequency(lm), rtol=1e-10)


def test_a_pair_near_the_third_harmonic_is_a_master():
    # Critical pair i (mu unfolded); x1^3 drives a pair at 3.02 i (damping 0.05: a
    # divisor 3 i - s of 0.054 on a manifold over the critical pair alone), which
    # feeds back into the critical pair; a pair at 2.97 i that the force does not
    # reach is no master. Against the exact cycle (shooting on the full system).
    blocks = ((None, 1.0), (-0.05, 3.02), (-0.05, 2.97))

    def jac(mu):
        z = jnp.zeros((6, 6))
        for k, (a, w) in enumerate(blocks):
            a = mu if a is None else a
            z = z.at[k, k].set(a).at[k + 3, k + 3].set(a).at[k, k + 3].set(-w)
            z = z.at[k + 3, k].set(w)
        return z

    def force(z):
        x1, x2, _, y1, _, _ = z
        r2 = x1**2 + y1**2
        zero = 0.0 * x1
        return jnp.stack([-r2 * x1 + 4.0 * x2 * x1**2, zero, zero, -r2 * y1, x1**3, zero])

    def field(t, z, mu):
        return jac(mu) @ z + force(z)

    modes = {name: manifold_of(parametrise_hopf(jac, force, 0.0, 6, 7, masters=ms), 7,
                               jacobian=jac, force=force)
             for name, ms in (("default", None), ("one pair", []))}
    np.testing.assert_allclose(modes["default"].eigenvalues, [1j, -0.05 + 3.02j], atol=1e-12)
    mu = 0.1
    z, period = modes["default"].cycle_guess(mu)
    orbit = jp.periodic_orbit(field, jnp.asarray(z[0]), period, jnp.asarray(mu), section=3)
    assert jp.RESULTS.successful == orbit.result
    exact = np.abs(np.asarray(orbit.states)[:, :3]).max()
    err = {k: abs(m.max_deflection(mu) / exact - 1) for k, m in modes.items()}
    assert err["default"] < 1e-3 and err["one pair"] > 0.02, err


def test_the_real_monomial_basis_of_eight_pairs_expands_each_complex_monomial():
    """Eight master pairs (16 real coordinates) to degree 5: a dense table of the
    monomials' keys would hold 6^16 entries (22 TB). Each `p^m` (`p = (a, conj a)`)
    equals its expansion in the real monomials of `y = (Re a, Im a)`."""
    r, rng = 8, np.random.default_rng(1)
    m = np.zeros((40, 2 * r + 1), int)
    for row in m:  # random monomials of degree 1 to 5 in p, mu^0
        for j in rng.integers(0, 2 * r, size=rng.integers(1, 6)):
            row[j] += 1
    monomials, alpha, up, ((rows, cols, weights),) = _basis(m)
    assert alpha.shape[0] == sum(math.comb(k + 2 * r - 1, k) for k in range(6))
    a = rng.standard_normal(r) + 1j * rng.standard_normal(r)
    y = np.concatenate([a.real, a.imag])
    direct = np.prod(np.concatenate([a, np.conj(a)])[None, :] ** m[:, :-1], axis=1)
    values = np.asarray(basis_values(jnp.asarray(y[None, :]), monomials))[0]
    expanded = np.zeros(m.shape[0], complex)
    np.add.at(expanded, cols, weights * values[rows])
    np.testing.assert_allclose(expanded, direct, rtol=1e-12, atol=1e-12)
    # `up[b, j]`: the position of `alpha_b + e_j`, or `B` past the top degree
    inside = alpha.sum(axis=1) < monomials.top
    b = np.flatnonzero(inside)[rng.integers(0, inside.sum(), 20)]
    j = rng.integers(0, 2 * r, 20)
    np.testing.assert_array_equal(alpha[up[b, j]], alpha[b] + np.eye(2 * r, dtype=int)[j])
    assert np.all(up[~inside] == alpha.shape[0])
