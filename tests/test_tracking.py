import json
import math
import sys

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import linear_sum_assignment

import jaxplate as jp
from jaxplate._analyses.tracking import track_branches
from jaxplate._app.plotting_tracked import plot_tracked
from jaxplate._models.linear import LinearModel

SEED_GRID = np.linspace(0.0, 800.0, 401)


@pytest.fixture(scope="module")
def seed_model():
    return jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes=8), 3)


@pytest.fixture(scope="module")
def seed_tracked(seed_model):
    return track_branches(seed_model, SEED_GRID)


def _dry_hz(i, j, a, b, h=0.02, E=2e11, nu=0.3, rho=7800.0):
    # omega_ij = pi^2 (i^2/a^2 + j^2/b^2) sqrt(D / (rho h)), Leissa, NASA SP-160 eq. 4.25.
    d = E * h**3 / (12 * (1 - nu**2))
    return math.pi**2 * (i**2 / a**2 + j**2 / b**2) * math.sqrt(d / (rho * h)) / (2 * math.pi)


def test_vacuum_branches_are_flat_at_the_dry_frequencies():
    a, b = 0.6, 0.4
    model = jp.linear_model(jp.Plate(a=a, b=b), None, 3)
    tb = track_branches(model, np.linspace(0.0, 300.0, 7))
    assert tb.num_branches == 9 and tb.collisions == ()
    labels = {tuple(int(x) for x in lab) for lab in tb.label}
    assert labels == {(i, j) for i in (1, 2, 3) for j in (1, 2, 3)}
    for k in range(tb.num_branches):
        i, j = tb.label[k]
        np.testing.assert_allclose(tb.frequency_hz[k], _dry_hz(i, j, a, b), rtol=1e-10)
        np.testing.assert_allclose(tb.growth[k], 0.0, atol=1e-9)
        assert tb.min_mac[k] > 1 - 1e-12


def test_branches_partition_the_spectrum(seed_model, seed_tracked):
    tb = seed_tracked
    eigs = jp.eigenvalue_sweep(seed_model, tb.speeds)
    w = tb.reference_frequency
    for s in range(0, tb.speeds.size, 7):
        spectrum = eigs[s][eigs[s].imag >= -1e-7 * w]
        mine = tb.eigenvalues[:, s][np.isfinite(tb.eigenvalues[:, s])]
        assert mine.size == spectrum.size
        # Each spectrum member is taken by exactly one branch. At V = 0 the square
        # plate's (1,2)/(2,1) pair is degenerate, so nearest-member matching is ill
        # posed: pair them by an optimal assignment, which is a permutation.
        dist = np.abs(spectrum[:, None] - mine[None, :])
        rows, cols = linear_sum_assignment(dist)
        assert sorted(cols.tolist()) == list(range(mine.size))
        assert dist[rows, cols].max() < 1e-7 * w


def test_labels_partition_the_basis_where_wet_modes_mix():
    # In water the square plate's (1,3) and (3,1) couple (equal parities) into their
    # sum and difference, with equal weights: labelling each branch by its largest
    # component gave (1,3) twice and no (3,1). Every sine mode of the 4 x 4 basis
    # must label exactly one starting branch.
    model = jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes=8), 4)
    tb = track_branches(model, np.linspace(0.0, 100.0, 5))
    start = [tuple(int(x) for x in tb.label[k]) for k in range(tb.num_branches)
             if tb.parent[k] < 0]
    assert sorted(start) == [(i, j) for i in range(1, 5) for j in range(1, 5)]


def test_seed_11_branch_falls_to_zero_at_divergence(seed_model, seed_tracked):
    tb = seed_tracked
    vd = float(seed_model.divergence_speeds()[0])
    k = tb.find(1, 1)
    v, f = tb.speeds, tb.frequency_hz[k]
    below = v < vd
    assert np.all(np.diff(f[below]) < 0)
    assert f[below][-1] < 0.01 * f[0]
    step = SEED_GRID[1] - SEED_GRID[0]
    just_above = (v > vd) & (v < vd + 20 * step)
    assert np.all(f[just_above] == 0) and np.all(tb.growth[k][just_above] > 0)
    div = [c for c in tb.collisions if c.kind == "divergence"]
    assert div[0].v_from <= vd <= div[0].v_to and div[0].v_to - div[0].v_from <= step
    assert k in div[0].branches
    # The decaying partner -sigma is a new branch split from (1,1).
    (child,) = [b for b in div[0].branches if b != k]
    assert tb.parent[child] == k
    np.testing.assert_allclose(tb.growth[child][just_above], -tb.growth[k][just_above])


def test_seed_branches_are_continuous_away_from_collisions(seed_tracked):
    tb = seed_tracked
    v = tb.speeds
    dv = np.diff(v)
    centres = [0.5 * (c.v_from + c.v_to) for c in tb.collisions]
    away = np.ones(dv.size, dtype=bool)
    for vc in centres:
        away &= (np.abs(v[:-1] - vc) > 5.0) & (np.abs(v[1:] - vc) > 5.0)
    # Away from collisions no branch slope exceeds ~5 Hz per m/s (measured);
    # swapping two branches at a 2 m/s step would jump by their gap.
    slope_bound = 10.0
    for k in range(tb.num_branches):
        df = np.abs(np.diff(tb.frequency_hz[k]))
        ok = np.isfinite(df) & away
        assert np.all(df[ok] <= slope_bound * dv[ok]), tb.label_text(k)
        assert np.nanmin(tb.mac[k][1:][ok]) > 0.9


def test_seed_flutter_branches_share_frequency(seed_model, seed_tracked):
    tb = seed_tracked
    smap = jp.stability_map(seed_model, 800.0, num=161)
    vf = smap.flutter_speed
    (col,) = [c for c in tb.collisions if c.kind == "coupled_mode_flutter"]
    assert col.v_from <= vf <= col.v_to
    assert len(col.branches) == 2
    b1, b2 = col.branches
    # Flow along x couples modes of opposite x-parity: (1,1) with (2,1).
    assert {tuple(tb.label[b1]), tuple(tb.label[b2])} == {(1, 1), (2, 1)}
    after = np.flatnonzero(tb.speeds >= col.v_to)[:40]
    before = np.flatnonzero(tb.speeds <= col.v_from)[-40:]
    f1, f2 = tb.frequency_hz[b1], tb.frequency_hz[b2]
    np.testing.assert_allclose(f1[after], f2[after], rtol=1e-9)
    np.testing.assert_allclose(tb.growth[b1][after], -tb.growth[b2][after], rtol=1e-7)
    assert np.all(np.abs(f1[before] - f2[before]) > 0)
    # The gap closes at the onset, at the frequency stability_map reports.
    flutter = [t for t in smap.transitions if t.kind == "coupled_mode_flutter"][0]
    np.testing.assert_allclose(f1[after[0]], flutter.frequency / (2 * math.pi), rtol=1e-3)
    assert abs(f1[before[-1]] - f2[before[-1]]) < 0.05 * abs(f1[before[0]] - f2[before[0]])


def _crossing_model():
    """Four uncoupled oscillators; (1,1) stiffens with V and (1,2) softens.

    `omega^2 / w^2 = 1 + k V^2, 4 - k V^2, 9, 16` with `k = 6e-4 (m/s)^-2`: (1,1)
    and (1,2) cross exactly at `V = 50` m/s and have swapped values at
    `V = 50 sqrt(2)`.
    """
    plate = jp.Plate()
    w2 = float(plate.dry_frequencies(1)[0]) ** 2
    # Written in rotated coordinates, so the shapes are not unit vectors and LAPACK
    # returns an arbitrary basis of the double eigenvalue at V = 50.
    skew = np.array([[0, 1, -2, 1], [-1, 0, 1, 2], [2, -1, 0, -1], [-1, -2, 1, 0.0]])
    q = scipy.linalg.expm(0.15 * skew)
    eye = np.eye(4)
    zero = np.zeros((4, 4))
    ks = w2 * q @ np.diag([1.0, 4.0, 9.0, 16.0]) @ q.T
    kv = w2 * q @ np.diag([6e-4, -6e-4, 0.0, 0.0]) @ q.T
    return LinearModel(eye, zero, ks, zero, kv, plate, None, 2, True), w2


@pytest.mark.parametrize("greedy", [False, True])
@pytest.mark.parametrize("coarse", [False, True])
def test_crossing_is_followed_by_shape_not_by_frequency(coarse, greedy, monkeypatch):
    if greedy:  # the fallback without scipy
        monkeypatch.setitem(sys.modules, "scipy.optimize", None)
    model, w2 = _crossing_model()
    if coarse:
        # One unrefined step to where (1,1) and (1,2) have traded values: matching
        # by eigenvalue alone would swap them; only the shapes tell them apart.
        speeds = np.array([0.0, 50 * math.sqrt(2), 80.0])
        tb = track_branches(model, speeds, max_refinements=0)
    else:
        speeds = np.linspace(0.0, 80.0, 17)
        assert 50.0 in speeds  # the exact double eigenvalue
        tb = track_branches(model, speeds)
    assert tb.speeds.size == speeds.size and tb.collisions == ()
    v = tb.speeds
    exact = {
        (1, 1): np.sqrt(w2 * (1 + 6e-4 * v**2)) / (2 * math.pi),
        (1, 2): np.sqrt(w2 * (4 - 6e-4 * v**2)) / (2 * math.pi),
        (2, 1): np.full(v.size, math.sqrt(9 * w2) / (2 * math.pi)),
        (2, 2): np.full(v.size, math.sqrt(16 * w2) / (2 * math.pi)),
    }
    for (i, j), f in exact.items():
        np.testing.assert_allclose(tb.frequency_hz[tb.find(i, j)], f, rtol=1e-10)
    assert np.all(tb.min_mac > 1 - 1e-10)
    # A frequency sort follows the lowest curve instead, which leaves (1,1) at the
    # crossing.
    eigs = jp.eigenvalue_sweep(model, v)
    lowest = np.sort(np.abs(eigs.imag), axis=1)[:, 0] / (2 * math.pi)
    assert np.max(np.abs(lowest - exact[(1, 1)]) / exact[(1, 1)]) > 0.3


def test_to_dict_and_figures(seed_tracked, tmp_path):
    d = json.loads(json.dumps(seed_tracked.to_dict()))
    assert len(d["branches"]) == seed_tracked.num_branches
    assert d["branches"][0]["name"] == "(1,1)"
    kinds = [c["kind"] for c in d["collisions"]]
    assert kinds == ["divergence", "restabilisation", "coupled_mode_flutter"]
    paths = plot_tracked(seed_tracked, tmp_path, title="seed")
    assert [p.name for p in paths] == ["vf_tracked.png", "vg_tracked.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_bad_grid_raises(seed_model):
    with pytest.raises(ValueError, match="strictly increasing"):
        track_branches(seed_model, [0.0, 10.0, 5.0])
    with pytest.raises(ValueError, match="max_step"):
        track_branches(seed_model, [0.0, 10.0], max_step=0.0)


def test_max_step_subdivides(seed_model):
    tb = track_branches(seed_model, [0.0, 100.0], max_step=10.0)
    np.testing.assert_allclose(tb.speeds, np.linspace(0.0, 100.0, 11))


def _shuffled_sweep(sweep, seed):
    """`eigenvalue_sweep` with its members in a random order and its eigenvectors
    as another LAPACK might return them: other phases, round-off of 1e-9."""
    rng = np.random.default_rng(seed)

    def shuffled(system, speeds, vectors=False):
        lam, z = (np.asarray(x) for x in sweep(system, speeds, vectors=True))
        p = rng.permutation(lam.shape[1])
        phase = np.exp(2j * math.pi * rng.uniform(size=(z.shape[0], 1, z.shape[2])))
        z = z * phase * (1 + 1e-9 * rng.standard_normal(z.shape))
        return lam[:, p], z[:, :, p]

    return shuffled


@pytest.mark.parametrize("seed", [0, 1, 5])
def test_lower_branch_takes_the_growing_member_whatever_the_solver_order(seed_model, seed,
                                                                          monkeypatch):
    # Past a coupled-mode coalescence both members share one frequency and, at the
    # collision, one shape: a label chosen by the MAC was round-off (two machines
    # gave (1,1) and (2,1) growing). The rule: the branch lower in frequency before
    # the collision takes the growing member, and keeps it.
    import jaxplate._analyses.tracking as tracking

    monkeypatch.setattr(tracking, "eigenvalue_sweep",
                        _shuffled_sweep(tracking.eigenvalue_sweep, seed))
    tb = track_branches(seed_model, np.linspace(0.0, 700.0, 141))
    (col,) = [c for c in tb.collisions if c.kind == "coupled_mode_flutter"]
    i = np.flatnonzero(tb.speeds <= col.v_from)[-1]
    low, high = sorted(col.branches, key=lambda b: tb.frequency_hz[b][i])
    after = tb.speeds >= col.v_to
    assert np.all(tb.growth[low][after] > 0) and np.all(tb.growth[high][after] < 0)
    assert tb.label_text(low) == "(1,1)"


@pytest.mark.parametrize("seed", [0, 1, 2, 5])
def test_a_diverged_branch_stays_the_growing_member_whatever_the_solver_order(
        seed_model, seed, monkeypatch):
    # Past a divergence the pair +-sigma of a conservative model has nearly one shape,
    # so the MAC alone let round-off choose which member continued the branch (the
    # default job printed zeta +1 on (1,1)'s real segment under one compilation and
    # -1 under another). The rule: the branch continues as +sigma, its child is -sigma.
    import jaxplate._analyses.tracking as tracking

    monkeypatch.setattr(tracking, "eigenvalue_sweep",
                        _shuffled_sweep(tracking.eigenvalue_sweep, seed))
    tb = track_branches(seed_model, np.linspace(0.0, 800.0, 81))
    k = tb.find(1, 1)
    real = (tb.frequency_hz[k] == 0) & np.isfinite(tb.growth[k])
    assert real.sum() >= 5
    assert np.all(tb.growth[k][real] > 0)
    children = np.flatnonzero(tb.parent == k)
    assert children.size >= 1
    for c in children:
        alive = np.isfinite(tb.growth[c]) & real
        assert np.all(tb.growth[c][alive] < 0)


@pytest.mark.parametrize("root", [1e-13, -1e-13])
def test_a_branch_through_the_double_root_of_its_divergence_continues_growing(
        seed_model, root, monkeypatch):
    # On a grid that holds the divergence speed, the pair is a double root there and
    # its sign is round-off: `-1.3e-16` on one machine made the double root's
    # frequency-ordering a tie, decided as "swap", and the default job's (1,1) then
    # continued as -sigma (zeta +1) where the docs quoted -1. Here the solver's
    # double root is set to one value of either sign: the branch must still continue
    # as +sigma, and the flutter summary reads zeta 0 at the root itself.
    import jaxplate._analyses.tracking as tracking
    from jaxplate._app.flutter_summary import summary_rows

    vd = float(seed_model.divergence_speeds()[0])
    sweep = tracking.eigenvalue_sweep

    def double_root(system, speeds, vectors=False):
        lam, z = (np.array(x) for x in sweep(system, speeds, vectors=True))
        for s in np.flatnonzero(np.asarray(speeds) == vd):
            pair = np.argsort(np.abs(lam[s]))[:2]
            assert np.all(np.abs(lam[s, pair]) < 1e-3 * np.abs(lam[s]).max())
            lam[s, pair] = root
        return lam, z

    monkeypatch.setattr(tracking, "eigenvalue_sweep", double_root)
    grid = np.sort(np.append(np.linspace(0.0, 520.0, 53), vd))
    tb = track_branches(seed_model, grid)
    k = tb.find(1, 1)
    past = (tb.speeds > vd) & (tb.frequency_hz[k] == 0) & np.isfinite(tb.growth[k])
    assert past.sum() >= 5 and np.all(tb.growth[k][past] > 0)
    rows = [r for r in summary_rows(tb, points=tb.speeds.size) if r["label"] == "(1,1)"]
    zeta = {r["speed_m_s"]: r["damping_ratio_zeta"] for r in rows}
    assert zeta[vd] == 0.0
    assert all(z == -1.0 for v, z in zeta.items() if v > vd and v in tb.speeds[past])


def _window_model():
    """Two oscillators with a circulatory coupling that is complex on a window:
    `K / w^2 = [[1 + k V^2, 0.2], [-0.2, 2 - k V^2]]`, `k = 1e-4 (m/s)^-2`, has complex
    eigenvalues where `|1 - 2 k V^2| < 0.4`, `V` in (54.8, 83.7) m/s: a coalescence
    flutter pair that separates again."""
    plate = jp.Plate()
    w2 = float(plate.dry_frequencies(1)[0]) ** 2
    zero = np.zeros((2, 2))
    ks = w2 * np.array([[1.0, 0.2], [-0.2, 2.0]])
    return LinearModel(np.eye(2), zero, ks, zero, w2 * np.diag([1e-4, -1e-4]), plate, None,
                       (2, 1), False)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_flutter_pair_keeps_its_roles_to_where_it_separates(seed, monkeypatch):
    import jaxplate._analyses.tracking as tracking

    monkeypatch.setattr(tracking, "eigenvalue_sweep",
                        _shuffled_sweep(tracking.eigenvalue_sweep, seed))
    tb = track_branches(_window_model(), np.linspace(0.0, 120.0, 25))
    on, off = tb.collisions
    assert (on.kind, off.kind) == ("coalescence_flutter", "flutter_end")
    assert on.v_from < math.sqrt(0.3e4) < on.v_to and off.v_from < math.sqrt(0.7e4) < off.v_to
    low, high = tb.find(1, 1), tb.find(2, 1)
    v = tb.speeds
    window = (v >= on.v_to) & (v <= off.v_from)
    # The lower branch takes the growing member, keeps it, and leaves the pair at
    # the lower frequency.
    assert np.all(tb.growth[low][window] > 0) and np.all(tb.growth[high][window] < 0)
    after = v >= off.v_to
    assert np.all(tb.frequency_hz[low][after] < tb.frequency_hz[high][after])
