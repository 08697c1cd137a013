import jax
import numpy as np
import pytest

import jaxplate as jp
from jaxplate._analyses.eigencounts import unstable_counts as _counts


@pytest.fixture(scope="module")
def seed_model():
    return jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes=8), 3)


@pytest.fixture(scope="module")
def seed_map(seed_model):
    return jp.stability_map(seed_model, 800.0, num=161)


def test_divergence_speeds_make_the_stiffness_singular(seed_model):
    vd = np.asarray(seed_model.divergence_speeds())
    assert np.all(np.diff(vd[np.isfinite(vd)]) >= 0)
    for v in vd[:3]:
        k = np.asarray(seed_model.stiffness_at(v))
        ks = np.asarray(seed_model.stiffness)
        # Smallest eigenvalue of Ks^-1/2 K(V) Ks^-1/2 is zero at a divergence speed.
        d = 1 / np.sqrt(np.diag(ks))
        ev = np.linalg.eigvalsh(d[:, None] * k * d[None, :])
        assert np.abs(ev).min() < 1e-12
        assert np.abs(ev).min() < 1e-6 * np.abs(ev).max()
    # One real eigenvalue of the first-order matrix passes through zero.
    omega = float(seed_model.reference_frequency)
    below = _counts(np.asarray(seed_model.eigenvalues(vd[0] * 0.999)), omega)
    above = _counts(np.asarray(seed_model.eigenvalues(vd[0] * 1.001)), omega)
    assert below == (0, 0) and above == (1, 0)


def test_stability_map_covers_the_range_and_matches_the_spectrum(seed_model, seed_map):
    ivs = seed_map.intervals
    assert ivs[0].v_from == 0.0 and ivs[-1].v_to == 800.0
    for i0, i1 in zip(ivs[:-1], ivs[1:]):
        assert i0.v_to == i1.v_from
        assert (i0.real_unstable, i0.complex_unstable) != (i1.real_unstable, i1.complex_unstable)
    omega = float(seed_model.reference_frequency)
    for iv in ivs:
        mid = 0.5 * (iv.v_from + iv.v_to)
        eigs = np.asarray(seed_model.eigenvalues(mid))
        # Independent count: Hamiltonian quadruplets, growth > 1e-6 omega_11.
        grow = eigs.real > 1e-6 * omega
        real = eigs.imag == 0
        assert (iv.real_unstable, iv.complex_unstable) == (
            int(np.sum(grow & real)),
            int(np.sum(grow & ~real)),
        )
    # The seed picture: divergence, gyroscopic restabilisation, coupled-mode flutter.
    kinds = [t.kind for t in seed_map.transitions]
    assert kinds[:3] == ["divergence", "restabilisation", "coupled_mode_flutter"]
    assert ivs[0].stable and ivs[2].stable and not ivs[1].stable
    vd = np.asarray(seed_model.divergence_speeds())
    assert seed_map.transitions[0].speed == vd[0]
    assert seed_map.transitions[1].speed == vd[1]


def test_flutter_onset_is_a_collision_located_to_1e8(seed_model, seed_map):
    vf = seed_map.flutter_speed
    ft = [t for t in seed_map.transitions if t.kind == "coupled_mode_flutter"][0]
    # Independent location: below onset the two colliding frequencies approach
    # each other with (w1 - w2)^2 linear in V (a square-root fold); extrapolate
    # the squared gap from four speeds just below onset to zero.
    deltas = np.array([2e-6, 4e-6, 6e-6, 8e-6])
    speeds = vf * (1 - deltas)
    gaps = []
    for v in speeds:
        w = np.sort(np.abs(np.asarray(seed_model.eigenvalues(v)).imag))
        w = np.unique(np.round(w, 9))
        k = np.argsort(np.abs(w - ft.frequency))[:2]
        gaps.append((w[k[0]] - w[k[1]]) ** 2)
    fit = np.polyfit(speeds - vf, gaps, 2)
    roots = np.roots(fit).real + vf
    v_collision = roots[np.argmin(np.abs(roots - vf))]
    assert abs(v_collision - vf) / vf < 1e-8
    # The merged pair leaves the axis just above onset with the collision frequency.
    eigs = np.asarray(seed_model.eigenvalues(vf * (1 + 1e-6)))
    k = np.argmax(eigs.real)
    assert eigs.real[k] > 0
    np.testing.assert_allclose(abs(eigs.imag[k]), ft.frequency, rtol=1e-3)


def test_vacuum_is_stable_at_every_speed():
    model = jp.linear_model(jp.Plate(), None, 2)
    smap = jp.stability_map(model, 500.0, num=11)
    assert len(smap.intervals) == 1 and smap.intervals[0].stable
    assert smap.flutter_speed is None
    assert np.all(np.isinf(np.asarray(model.divergence_speeds())))


def test_divergence_converges_monotonically_in_both_mode_counts():
    # Rayleigh-Ritz: enlarging the plate space (Ns) or the circulation space (N1)
    # can only lower the first divergence speed (Kf grows in Loewner order).
    plate = jp.Plate()

    def vd(ns, n1):
        return float(
            jp.linear_model(plate, jp.PotentialFlow(circulation_modes=n1), ns).divergence_speeds()[
                0
            ]
        )

    by_n1 = np.array([vd(3, n1) for n1 in (6, 8, 12, 16)])  # N1 >= Ns + 2
    by_ns = np.array([vd(ns, 12) for ns in (1, 2, 3, 4)])
    for seq in (by_n1, by_ns):
        assert np.all(np.diff(seq) <= 1e-12 * seq[0])
    # Converging: the N1 increments shrink, and the N1 = 16 value is within 1.5 %
    # of the N1 = 12 value.
    inc = -np.diff(by_n1)
    assert inc[-1] < inc[0]
    assert (by_n1[-2] - by_n1[-1]) / by_n1[-1] < 0.015


def test_divergence_speed_gradient_matches_finite_differences():
    def vd(h, a):
        plate = jp.Plate(h=h, a=a)
        return jp.linear_model(plate, jp.PotentialFlow(circulation_modes=6), 2).divergence_speeds()[
            0
        ]

    gh, ga = jax.grad(vd, argnums=(0, 1))(0.02, 0.5)
    for x0, g, i in ((0.02, gh, 0), (0.5, ga, 1)):
        e = 1e-5 * x0
        args_p, args_m = [0.02, 0.5], [0.02, 0.5]
        args_p[i] += e
        args_m[i] -= e
        fd = (vd(*args_p) - vd(*args_m)) / (2 * e)
        np.testing.assert_allclose(g, fd, rtol=1e-7)
    # Physics: thicker plates diverge later (V ~ h^(3/2) for a fixed fluid).
    assert gh > 0
    np.testing.assert_allclose(gh * 0.02 / vd(0.02, 0.5), 1.5, rtol=1e-6)


def test_bad_speed_ranges():
    model = jp.linear_model(jp.Plate(), None, 1)
    with pytest.raises(ValueError, match="v_max"):
        jp.stability_map(model, 10.0, v_min=20.0)
    with pytest.raises(ValueError, match="v_max"):
        jp.stability_map(model, float("nan"))
    with pytest.raises(ValueError, match="v_min"):
        jp.stability_map(model, 10.0, v_min=-1.0)
    with pytest.raises(ValueError, match="speeds"):
        jp.eigenvalue_sweep(model, [0.0, float("nan")])


def test_float32_smoke():
    with jax.enable_x64(False), pytest.warns(UserWarning, match="float32"):
        model = jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes=4), 2)
        vd = float(model.divergence_speeds()[0])
    ref = float(
        jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes=4), 2).divergence_speeds()[0]
    )
    assert abs(vd - ref) / ref < 1e-4


def test_float32_stability_map_matches_float64_to_float32_precision():
    # The float32 spectrum near a collision is off by ~sqrt(eps) (1e-4 omega_11),
    # far above the growth threshold: a map made of it had hundreds of spurious
    # "flutter" transitions from 16 m/s. The map must be the float64 one to float32
    # precision.
    def transitions():
        model = jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes=8), 4)
        smap = jp.stability_map(model, 800.0, num=81)
        return [(t.kind, t.speed) for t in smap.transitions], model.mass.dtype

    with jax.enable_x64(False), pytest.warns(UserWarning, match="float32"):
        single, dtype = transitions()
    assert dtype == np.float32
    double, _ = transitions()
    assert [k for k, _ in single] == [k for k, _ in double]
    assert [k for k, _ in double] == ["divergence", "restabilisation", "coupled_mode_flutter"]
    np.testing.assert_allclose([v for _, v in single], [v for _, v in double], rtol=1e-5)


def test_windows_narrower_than_the_sampling_step_are_found():
    # A 0.5 mm plate in water: divergence at 1.6 m/s and flutter windows as narrow as
    # 0.01 m/s, asked for on [0, 5000] m/s with 201 samples (25 m/s apart). Before,
    # the window 2.74-3.64 m/s was labelled stable and the flutter speed came out
    # 70 % high. Against an independent brute-force count on a 1 mm/s grid, every
    # interval of the map must carry the right unstable counts.
    model = jp.linear_model(jp.Plate(h=0.0005), jp.PotentialFlow(circulation_modes=8), 3)
    with pytest.warns(UserWarning, match="first sampling step"):
        smap = jp.stability_map(model, 5000.0, num=201)
    grid = np.linspace(0.0, 8.0, 8001)
    omega = float(model.reference_frequency)
    brute = [_counts(e, omega) for e in jp.eigenvalue_sweep(model, grid)]
    edges = np.array([t.speed for t in smap.transitions])
    assert edges.size > 10
    checked = 0
    for v, c in zip(grid, brute):
        if np.min(np.abs(edges - v)) < 2e-3:
            continue  # within a grid step of a transition
        iv = next(i for i in smap.intervals if i.v_from <= v <= i.v_to)
        assert (iv.real_unstable, iv.complex_unstable) == c, v
        checked += 1
    assert checked > 7500
    first_flutter = min(t.speed for t in smap.transitions if t.kind == "coupled_mode_flutter")
    assert smap.flutter_speed == first_flutter and 2.0 < first_flutter < 3.0


def test_assignment_is_scipys_optimal_assignment():
    # The stability map's matching (plain Python, so it needs no scipy) gives
    # scipy's optimal pairs, square and rectangular, not just a cheap one.
    from scipy.optimize import linear_sum_assignment

    from jaxplate._analyses.stability import assignment

    rng = np.random.default_rng(7)
    for _ in range(300):
        cost = rng.normal(size=(rng.integers(1, 13), rng.integers(1, 13)))
        rows, cols = assignment(cost)
        ref_rows, ref_cols = linear_sum_assignment(cost)
        np.testing.assert_array_equal(rows, ref_rows)
        np.testing.assert_array_equal(cols, ref_cols)
    # A case where picking the cheapest pair first is not optimal.
    cost = np.array([[1.0, 2.0], [2.0, 100.0]])
    rows, cols = assignment(cost)
    assert cost[rows, cols].sum() == 4.0
    with pytest.raises(ValueError, match="cost"):
        assignment(np.array([[1.0, np.inf]]))
    # Nothing to pair, either way round; and near-diagonal costs (the usual case,
    # each row's cheapest column its own) give scipy's pairs too.
    for shape in ((0, 0), (0, 3), (3, 0)):
        rows, cols = assignment(np.zeros(shape))
        assert rows.size == cols.size == 0
    for _ in range(100):
        n = int(rng.integers(1, 9))
        cost = np.abs(rng.normal(size=(n, n))) + 10.0 * (1 - np.eye(n))
        cost = cost[:, rng.permutation(n)]
        rows, cols = assignment(cost)
        np.testing.assert_array_equal(cols, linear_sum_assignment(cost)[1])


def _resolved_one(m0, m1, near_divergence, collision=np.nan):
    """The per-interval test as `stability._resolved` made it before it checked
    the intervals together (reference for the batched one; members given): the two
    members nearest a located `collision` (a point, or NaN) are not checked."""
    from jaxplate._analyses.stability import (
        _DEGENERATE,
        _MOTION_FRACTION,
        IMAG_TOL,
        assignment,
    )

    if m0.size != m1.size:
        return False
    if not (np.all(np.isfinite(m0)) and np.all(np.isfinite(m1))):
        return True
    cost = np.abs(m0[:, None] - m1[None, :])
    rows, cols = assignment(cost)
    a, b = m0[rows], m1[cols]
    motion = cost[rows, cols]
    if near_divergence:
        keep = (np.abs(a.imag) > IMAG_TOL) & (np.abs(b.imag) > IMAG_TOL)
        if np.any(keep):
            keep[np.flatnonzero(keep)[np.argmin(np.abs(a[keep]))]] = False
    else:
        keep = np.ones(a.size, bool)
    if np.isfinite(collision):
        keep[np.argsort(np.abs(a - collision))[:2]] = False
    a, b, motion = a[keep], b[keep], motion[keep]
    reach = motion[:, None] + motion[None, :]
    for z in (a, b):
        d = np.abs(z[:, None] - z[None, :])
        d[d < _DEGENERATE] = np.inf
        np.fill_diagonal(d, np.inf)
        if np.any(reach > _MOTION_FRACTION * d):
            return False
        off_axis = np.abs(z.imag) > IMAG_TOL
        if np.any(off_axis & (motion > _MOTION_FRACTION * np.abs(z.imag))):
            return False
    return True


def test_intervals_checked_together_as_one_at_a_time(seed_model):
    # The batched resolution test gives the per-interval verdicts, on intervals of
    # many widths across divergence, restabilisation and flutter (both verdicts
    # occur, with and without the divergence exemption), with ties in the
    # matching (a degenerate pair) and with member counts that differ.
    from jaxplate._analyses.stability import IMAG_TOL, _members, _resolved

    omega = float(seed_model.reference_frequency)
    rng = np.random.default_rng(3)
    speeds = np.sort(rng.uniform(0.0, 800.0, 300))
    eigs = jp.eigenvalue_sweep(seed_model, speeds)
    members = [z for z, _ in _members(eigs, omega, np.zeros(eigs.shape[1], int))]
    for e, m in zip(eigs, members):  # each spectrum's upper half-plane and real ones, in order
        z = np.asarray(e) / omega
        np.testing.assert_array_equal(m, z[z.imag >= -IMAG_TOL])
    i = rng.integers(0, speeds.size, 600)
    j = np.minimum(i + rng.integers(1, 6, i.size), speeds.size - 1)
    starts, ends = [members[k] for k in i], [members[k] for k in j]
    degenerate = members[0].copy()
    degenerate[1] = degenerate[0]  # two members at one point: the matching ties
    starts += [degenerate, members[0], members[0][:-1]]
    ends += [members[1], degenerate, members[1]]
    near = rng.random(len(starts)) < 0.5
    got = _resolved(starts, ends, near)
    want = [_resolved_one(m0, m1, n) for m0, m1, n in zip(starts, ends, near)]
    np.testing.assert_array_equal(got, want)
    assert 50 < np.sum(want) < len(want) - 50
    # With located collisions beside a third of the intervals (near a member of the
    # start), whose two nearest members are exempt; with labels of one set.
    collision = np.full(len(starts), np.nan, complex)
    for k in np.flatnonzero(rng.random(len(starts)) < 0.3):
        if starts[k].size:
            collision[k] = starts[k][rng.integers(starts[k].size)] + 1e-3
    labels = ([np.zeros(m.size, int) for m in starts], [np.zeros(m.size, int) for m in ends])
    got = _resolved(starts, ends, near, collision, labels=labels)
    want = [_resolved_one(m0, m1, n, c) for m0, m1, n, c in zip(starts, ends, near, collision)]
    np.testing.assert_array_equal(got, want)
    assert not np.array_equal(want, _resolved(starts, ends, near))  # the exemption acts
    assert len({m.size for m in members}) > 1  # counts change along the sweep


# Issue 24: the map's count changes are bisected together in one compiled program.
ALU = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)


def test_one_bracket_holding_several_changes_gives_each_of_them():
    # Damped piston theory at 3 modes has five Hopf transitions in [190, 400] m/s;
    # three samples put several into one bracket, which bisection must split.
    model = jp.linear_model(ALU, jp.PistonTheory(mach=2.0), 3, damping_ratios=0.005)
    fine = jp.stability_map(model, 400.0, v_min=190.0, num=101)
    coarse = jp.stability_map(model, 400.0, v_min=190.0, num=3)
    assert len(fine.transitions) == 5
    assert [t.kind for t in coarse.transitions] == [t.kind for t in fine.transitions]
    for a, b in zip(coarse.transitions, fine.transitions):
        assert (a.before, a.after) == (b.before, b.after)
        assert abs(a.speed - b.speed) < 2e-10 * b.speed
        np.testing.assert_allclose(a.frequency, b.frequency, rtol=1e-6)


def test_undamped_piston_spectrum_is_the_first_order_one():
    # Without velocity terms the map solves an n x n problem (+-sqrt of its
    # eigenvalues): the same spectrum as the 2n x 2n first-order matrix.
    model = jp.linear_model(ALU, jp.PistonTheory(mach=2.0, aerodynamic_damping=False),
                            (4, 1))
    smap = jp.stability_map(model, 400.0, num=9)
    kinds = {t.kind for t in smap.transitions}
    assert kinds == {"coalescence_flutter"}
    # Each onset is a collision of two members of the full first-order spectrum.
    omega = float(model.reference_frequency)
    for t in smap.transitions:
        for v, dc in ((t.speed * (1 - 1e-7), 0), (t.speed * (1 + 1e-7), 2)):
            counts = _counts(np.asarray(model.eigenvalues(v)), omega)
            assert counts[1] - t.before[1] == dc, (t, v, counts)
    for v, eigs in zip(smap.speeds, smap.eigenvalues):
        full = np.asarray(model.eigenvalues(v))
        gap = np.abs(eigs[:, None] - full[None, :])
        scale = np.abs(full).max()
        assert gap.min(axis=1).max() < 1e-9 * scale and gap.min(axis=0).max() < 1e-9 * scale


def test_default_map_transitions_are_the_newton_critical_points(seed_model):
    # The default range puts a grid sample on the first divergence speed; every
    # transition must still be the root of its defining system (divergence exact,
    # flutter Newton-refined), as `critical_points` finds it with its own check.
    smap = jp.stability_map(seed_model)
    pairs = jp.critical_points(seed_model)
    assert [t.kind for t in smap.transitions] == [t.kind for t, _ in pairs]
    assert "coupled_mode_flutter" in [t.kind for t in smap.transitions]
    for t, (_, p) in zip(smap.transitions, pairs):
        assert bool(p.converged), p.status
        assert abs(t.speed - float(p.speed)) < 1e-12 * float(p.speed), (t, float(p.speed))


def test_map_spectra_are_the_first_order_ones(seed_model):
    # The map solves uncoupled sets of modes apart, and below the first divergence
    # speed a symmetric problem: the same spectrum as the 2n x 2n matrix.
    vd = float(seed_model.divergence_speeds()[0])
    smap = jp.stability_map(seed_model, 1.8 * vd, num=13)
    assert smap.speeds[0] < vd < smap.speeds[-1]
    for v, eigs in zip(smap.speeds, smap.eigenvalues):
        full = np.asarray(seed_model.eigenvalues(v))
        gap = np.abs(eigs[:, None] - full[None, :])
        scale = np.abs(full).max()
        assert gap.min(axis=1).max() < 1e-9 * scale and gap.min(axis=0).max() < 1e-9 * scale


def test_a_transition_in_the_first_step_from_zero_is_located():
    """A bracket from v = 0 (the onset inside the first sampling step) is bisected to
    `rtol` like any other: its relative width is unbounded there."""
    air = jp.PistonTheory(mach=2.0, rho=0.54, aerodynamic_damping=False)
    plate = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
    model = jp.linear_model(plate, air, (4, 1))
    reference = jp.stability_map(model, 1000.0).flutter_speed
    with pytest.warns(UserWarning, match="first sampling step"):
        coarse = jp.stability_map(model, 1e5, num=5)
    assert coarse.flutter_speed == pytest.approx(reference, rel=1e-9)
