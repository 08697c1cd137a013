"""Rectangular plate mode sets `modes=(nx, ny)` (streamwise x spanwise).

Checks: a square set given as a pair is the same model as the int, bit for bit;
a rectangular set is the Galerkin sub-basis of the square `max(nx, ny)` set (sine
modes are orthogonal, the fluid and von Karman terms are Galerkin, so restriction
is exact); dry frequencies against the closed form; Dowell's piston-theory
`lambda_cr` from `(nx, 1)` sets (spanwise modes decouple) against an independent
chordwise NumPy model; clear errors for bad `modes`.
"""

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import seed_route_matrices

import jaxplate as jp
from jaxplate._analyses.equilibria import max_deflection
from jaxplate._physics.basis import mode_shape

PI = np.pi
PLATE = jp.Plate(a=0.6, b=0.4)
ALU = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
UNDAMPED = jp.PistonTheory(mach=2.0, aerodynamic_damping=False)
FLUIDS = {
    "vacuum": None,
    "potential": jp.PotentialFlow(circulation_modes=7),
    "piston": jp.PistonTheory(mach=2.0),
}
MATRICES = ("mass", "damping", "stiffness", "speed_damping", "speed_stiffness")
OPTIONS = dict(damping_ratios=0.02, inplane_loads=(2e3, -1e3), curvature=(0.3, -0.2))


def mode_numbers(modes) -> tuple[np.ndarray, np.ndarray]:
    """Mode numbers `(i, j)` of the flattened `nx x ny` basis, each of shape `(nx*ny,)`."""
    nx, ny = mode_shape(modes)
    i, j = np.meshgrid(np.arange(1, nx + 1), np.arange(1, ny + 1), indexing="ij")
    return i.reshape(-1), j.reshape(-1)


def _sub_index(nx, ny, n):
    """Flat indices of the `nx x ny` modes inside the `n x n` basis."""
    i, j = mode_numbers((nx, ny))
    return (i - 1) * n + (j - 1)


def _close(actual, expected, rtol):
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape
    scale = max(np.max(np.abs(expected)), 1e-300)
    assert np.max(np.abs(actual - expected)) <= rtol * scale


# ------------------------------------------------------------------ square as a pair


@pytest.mark.parametrize("fluid", FLUIDS, ids=str)
def test_square_pair_is_the_same_model(fluid):
    fl = FLUIDS[fluid]
    by_int = jp.linear_model(PLATE, fl, 3, **OPTIONS)
    by_pair = jp.linear_model(PLATE, fl, (3, 3), **OPTIONS)
    assert by_pair.modes == 3 and by_pair.mode_shape == (3, 3) and by_pair.size == 9
    for name in MATRICES:
        np.testing.assert_array_equal(getattr(by_pair, name), getattr(by_int, name))
    np.testing.assert_array_equal(by_pair.natural_frequencies(), by_int.natural_frequencies())
    np.testing.assert_array_equal(by_pair.dry_frequencies(), by_int.dry_frequencies())
    if fl is not None and by_int.conservative:
        np.testing.assert_array_equal(by_pair.divergence_speeds(), by_int.divergence_speeds())


def test_square_pair_same_von_karman_terms_and_design():
    theta = 1e-3 * np.random.default_rng(0).standard_normal(9)
    for method in ("dense", "matrix_free"):
        for edges, k in (("immovable", (0.0, 0.0)), ("movable", (0.3, -0.2))):
            a = jp.vonkarman_terms(PLATE, 3, edges=edges, curvature=k, method=method)
            b = jp.vonkarman_terms(PLATE, (3, 3), edges=edges, curvature=k, method=method)
            assert b.modes == 3
            np.testing.assert_array_equal(b(theta), a(theta))
            np.testing.assert_array_equal(b.potential(theta), a.potential(theta))
    design = jp.Design(PLATE, curvature=(0.3, -0.2))
    r_int, r_pair = jp.build(design, 3, nonlinear=True), jp.build(design, (3, 3), nonlinear=True)
    np.testing.assert_array_equal(r_pair.nonlinear_force(theta), r_int.nonlinear_force(theta))
    np.testing.assert_array_equal(r_pair.stiffness(0.0), r_int.stiffness(0.0))


# ------------------------------------------------------- rectangular as a sub-basis

SHAPES = ((4, 2), (2, 3))


@pytest.mark.parametrize("shape", SHAPES, ids=str)
@pytest.mark.parametrize("fluid", FLUIDS, ids=str)
def test_rectangular_is_the_sub_block_of_the_square(shape, fluid):
    fl = FLUIDS[fluid]
    n = max(shape)
    rect = jp.linear_model(PLATE, fl, shape, **OPTIONS)
    full = jp.linear_model(PLATE, fl, n, **OPTIONS)
    assert rect.modes == shape and rect.mode_shape == shape
    assert rect.size == shape[0] * shape[1]
    ix = _sub_index(*shape, n)
    for name in MATRICES:
        # Closed forms are exact sub-blocks; the potential flow's Schur complements
        # -rho P^T A^-1 P differ by BLAS round-off only (same A, P's columns a subset).
        _close(getattr(rect, name), np.asarray(getattr(full, name))[np.ix_(ix, ix)], 1e-12)


@pytest.mark.parametrize("shape", ((4, 2), (2, 3)), ids=str)
def test_potential_flow_seed_route_and_edge_basis_restrict(shape):
    n = max(shape)
    ix = np.ix_(_sub_index(*shape, n), _sub_index(*shape, n))
    water = jp.PotentialFlow(circulation_modes=6)
    rect, full = seed_route_matrices(water, PLATE, shape), seed_route_matrices(water, PLATE, n)
    ref = water.matrices(PLATE, shape)
    for name in ("added_mass", "speed_damping", "speed_stiffness"):
        _close(getattr(rect, name), np.asarray(getattr(full, name))[ix], 1e-12)
        # The seed's route (quadrature, no integration by parts) agrees with the
        # closed-form route on the rectangular set too.
        _close(getattr(rect, name), getattr(ref, name), 1e-10)
    edge = jp.PotentialFlow(circulation_modes=4, basis=jp.EdgeBasis())
    rect, full = edge.matrices(PLATE, shape), edge.matrices(PLATE, n)
    for name in ("added_mass", "speed_damping", "speed_stiffness"):
        _close(getattr(rect, name), np.asarray(getattr(full, name))[ix], 1e-12)


VK_CASES = (((3, 2), "movable", (0.0, 0.0)), ((3, 2), "immovable", (0.0, 0.0)),
            ((1, 3), "movable", (0.3, -0.2)))


@pytest.mark.parametrize("shape, edges, k", VK_CASES, ids=str)
def test_von_karman_terms_restrict_exactly(shape, edges, k):
    n = max(shape)
    ix = _sub_index(*shape, n)
    rng = np.random.default_rng(1)
    theta = 1e-3 * rng.standard_normal(shape)
    embedded = np.zeros(n * n)
    embedded[ix] = theta.reshape(-1)
    full = jp.vonkarman_terms(PLATE, n, edges=edges, curvature=k, method="dense")
    dense = jp.vonkarman_terms(PLATE, shape, edges=edges, curvature=k, method="dense")
    free = jp.vonkarman_terms(PLATE, shape, edges=edges, curvature=k, method="matrix_free")
    assert dense.modes == shape and dense.cubic_tensor.shape == (ix.size,) * 4
    t = np.asarray(full.cubic_tensor)[np.ix_(ix, ix, ix, ix)]
    _close(dense.cubic_tensor, t, 1e-13)
    if dense.shell:
        q = np.asarray(full.quadratic_tensor)[np.ix_(ix, ix, ix)]
        _close(dense.quadratic_tensor, q, 1e-13)
        _close(dense.linear, np.asarray(full.linear)[np.ix_(ix, ix)], 1e-13)
    r_full = np.asarray(full(embedded))[ix]
    for terms in (dense, free):
        # Flat in, flat out; (nx, ny) in, (nx, ny) out.
        _close(terms(theta.reshape(-1)), r_full, 1e-12)
        _close(np.asarray(terms(theta)).reshape(-1), r_full, 1e-12)
        _close(terms.potential(theta), full.potential(embedded), 1e-12)
    # The public force infers (nx, ny) from theta's shape.
    _close(np.asarray(jp.vonkarman_force(PLATE, theta, edges=edges, curvature=k)).ravel(),
           r_full, 1e-12)


def test_von_karman_single_mode_closed_form_in_a_strip_set():
    # DESIGN 4: R_11 = (a b / 4)(E h pi^4 / 16)(1/a^4 + 1/b^4) theta^3, any (nx, ny).
    theta = np.zeros((4, 1))
    theta[0, 0] = 2e-3
    r = np.asarray(jp.vonkarman_terms(PLATE, (4, 1))(theta))
    a, b = float(PLATE.a), float(PLATE.b)
    expect = a * b / 4 * float(PLATE.E * PLATE.h) * PI**4 / 16 * (1 / a**4 + 1 / b**4) * 2e-3**3
    np.testing.assert_allclose(r[0, 0], expect, rtol=1e-13)
    # (1,1) forces (3,1) (and (1,3), outside this set), nothing else.
    assert abs(r[2, 0]) > 1e-3 * abs(expect)
    np.testing.assert_allclose(r[[1, 3], 0], 0.0, atol=1e-14 * abs(expect))


# ------------------------------------------------------------------ closed forms


@pytest.mark.parametrize("shape", ((6, 2), (1, 4), (3, 3)), ids=str)
def test_dry_frequencies_closed_form(shape):
    model = jp.linear_model(PLATE, None, shape)
    i, j = mode_numbers(shape)
    a, b = float(PLATE.a), float(PLATE.b)
    omega = PI**2 * (i**2 / a**2 + j**2 / b**2) * np.sqrt(float(PLATE.D / PLATE.mass_per_area))
    np.testing.assert_allclose(model.natural_frequencies(), np.sort(omega), rtol=1e-13)
    np.testing.assert_allclose(model.dry_frequencies(), np.sort(omega), rtol=1e-13)
    # Basis order (i-1) ny + (j-1): the stiffness diagonal over the mass is omega^2.
    np.testing.assert_allclose(np.diag(model.stiffness) / np.diag(model.mass), omega**2,
                               rtol=1e-13)


def test_max_deflection_and_tracking_labels_on_rectangular_sets():
    n, shape = 4, (4, 2)
    ix = _sub_index(*shape, n)
    theta = np.random.default_rng(2).standard_normal((3, 8))
    embedded = np.zeros((3, n * n))
    embedded[:, ix] = theta
    np.testing.assert_allclose(max_deflection(theta, shape), max_deflection(embedded, n),
                               rtol=1e-14)
    model = jp.linear_model(PLATE, None, shape)
    tracked = jp.track_branches(model, np.array([0.0, 1.0]))
    i, j = mode_numbers(shape)
    omega = i**2 / float(PLATE.a) ** 2 + j**2 / float(PLATE.b) ** 2
    # In vacuo each branch is one sine mode: its label is that mode, and the
    # labels are a partition of the (4, 2) basis (j <= 2 everywhere).
    labels = {tuple(int(x) for x in lab) for lab in tracked.label}
    assert labels == set(zip(i.tolist(), j.tolist()))
    k = tracked.find(3, 2)
    lowest = int(np.argmin(tracked.frequency_hz[:, 0]))
    assert tuple(tracked.label[lowest]) == (1, 1)
    np.testing.assert_allclose(
        2 * PI * tracked.frequency_hz[k, 0],
        PI**2 * omega[2 * 2 + 1] * np.sqrt(float(PLATE.D / PLATE.mass_per_area)), rtol=1e-10)


def test_backbone_master_checked_against_the_rectangular_shape():
    rom = jp.build(jp.Design(PLATE), (3, 1), nonlinear=True)
    with pytest.raises(ValueError, match=r"1 <= j <= 1"):
        jp.backbone(rom, 0.0, PLATE.h * jnp.array([0.5]), master=(1, 2))


# ---------------------------------------------------- piston theory: Dowell's panel


def _chordwise_onset(n, aspect, lo, hi):
    """Independent NumPy `lambda_cr` of `n` chordwise modes of spanwise index 1:
    first complex eigenvalue of `diag(k4) + 2 lambda B` (undamped coalescence),
    `k4_m = ((m pi)^2 + (pi a/b)^2)^2`, by bisection (`test_piston.py`'s model)."""
    m = np.arange(1, n + 1)
    k4 = ((m * PI) ** 2 + (PI * aspect) ** 2) ** 2
    mm, nn = m[:, None], m[None, :]
    odd = (mm + nn) % 2 == 1
    bx = np.where(odd, 2.0 * mm * nn / np.where(odd, mm**2 - nn**2, 1), 0.0)

    def unstable(lam):
        ev = np.linalg.eigvals(np.diag(k4) + 2 * lam * bx)
        return np.max(np.abs(ev.imag)) > 1e-9 * np.max(np.abs(ev))

    assert not unstable(lo) and unstable(hi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return 0.5 * (lo + hi)


def _lam(plate, speed):
    return float(UNDAMPED.dynamic_pressure_parameter(plate, speed))


def _onset(plate, modes, lam_lo, lam_hi):
    """`lambda_cr` from the transition of `stability_map` on `[lam_lo, lam_hi]` (its
    bisection refines the speed; `test_piston.py` checks it to 1e-8)."""
    model = jp.linear_model(plate, UNDAMPED, modes)
    speed = UNDAMPED.speed_for_lambda
    smap = jp.stability_map(model, float(speed(plate, lam_hi)),
                            v_min=float(speed(plate, lam_lo)), num=5)
    t = smap.transitions[0]
    assert t.kind == "coalescence_flutter" and t.before == (0, 0)
    return _lam(plate, t.speed)


@pytest.fixture(scope="module")
def square_panel():
    """`lambda_cr` of the square panel from `(nx, 1)` sets, nx = 4, 6, 8, 10.

    Measured: 505.128, 511.844, 512.486, 512.602 (alternating in nx, limit
    512.650); the square `Ns x Ns` sets give the same numbers (README table).
    """
    return {nx: _onset(ALU, (nx, 1), 450.0, 600.0) for nx in (4, 6, 8, 10)}


def test_piston_strip_set_matches_the_chordwise_model(square_panel):
    for nx, lam in square_panel.items():
        np.testing.assert_allclose(lam, _chordwise_onset(nx, 1.0, 300.0, 700.0), rtol=1e-8)


def test_piston_strip_set_by_newton_as_the_readme():
    # The README's route: critical points refined by Newton on the defining system.
    model = jp.linear_model(ALU, UNDAMPED, (8, 1))
    cps = jp.critical_points(model, float(UNDAMPED.speed_for_lambda(ALU, 700.0)), num=41)
    points = [p for _, p in cps if p is not None]
    assert points[0].kind == "coalescence_flutter"
    np.testing.assert_allclose(_lam(ALU, points[0].speed),
                               _chordwise_onset(8, 1.0, 300.0, 700.0), rtol=1e-9)
    assert abs(_lam(ALU, points[0].speed) - 512.6) < 0.2


def test_piston_strip_set_equals_the_square_set():
    # Spanwise modes decouple under piston theory: (4, 1) and (4, 4) share lambda_cr.
    np.testing.assert_allclose(_onset(ALU, (4, 1), 450.0, 600.0),
                               _onset(ALU, 4, 450.0, 600.0), rtol=1e-9)


def test_piston_square_panel_converges_to_dowell(square_panel):
    # Dowell 1975: 512.6 (converged in chordwise modes; this basis' limit 512.65).
    lam = np.array([square_panel[n] for n in (4, 6, 8, 10)])
    assert np.all(np.diff(lam) > 0)  # even counts approach from below
    assert np.all(np.diff(np.abs(np.diff(lam))) < 0)
    assert abs(square_panel[8] - 512.6) < 0.2
    assert abs(square_panel[10] - 512.65) < 0.06


def test_piston_aspect_ratio_two_from_sixteen_chordwise_modes():
    # a/b = 2 (streamwise twice the span): the limit of this basis is 1106.649
    # (NumPy chordwise model, 24 modes: 1106.646); 16 x 1 modes reach 1106.62, a
    # model that a square set would need 256 modes for.
    wide = jp.Plate(a=0.5, b=0.25, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
    lam = _onset(wide, (16, 1), 1000.0, 1200.0)
    np.testing.assert_allclose(lam, _chordwise_onset(16, 2.0, 800.0, 1400.0), rtol=1e-8)
    assert abs(lam - 1106.649) < 0.05


# ------------------------------------------------------------------------ errors


BAD = (0, -2, 2.5, "4", (3,), (3, 2, 1), (0, 2), (2, -1), (2.5, 1), None)


@pytest.mark.parametrize("bad", BAD, ids=repr)
def test_bad_modes_raise_a_clear_error(bad):
    with pytest.raises(ValueError, match=r"`modes(\[[01]\])?`.*(nx, ny)"):
        jp.linear_model(PLATE, None, bad)
    with pytest.raises(ValueError, match=r"`modes"):
        jp.vonkarman_terms(PLATE, bad)
    with pytest.raises(ValueError, match=r"`modes"):
        jp.PistonTheory(mach=2.0).matrices(PLATE, bad)
    with pytest.raises(ValueError, match=r"`modes"):
        jp.build(jp.Design(PLATE), bad)


def test_mode_shape_accepts_ints_pairs_and_numpy():
    assert mode_shape(3) == (3, 3)
    assert mode_shape((5, 2)) == (5, 2)
    assert mode_shape([4, 4]) == (4, 4)
    assert mode_shape(np.array([6, 1])) == (6, 1)
    assert mode_shape(np.int64(2)) == (2, 2)
    assert mode_shape(4.0) == (4, 4)


def test_mismatched_terms_refused():
    lin = jp.linear_model(PLATE, None, (3, 2))
    with pytest.raises(ValueError, match=r"\(3, 2\)"):
        jp.reduced_model(lin, jp.vonkarman_terms(PLATE, (2, 3)))
    terms = jp.vonkarman_terms(PLATE, (3, 2))
    with pytest.raises(ValueError, match=r"\(6,\) or \(3, 2\)"):
        terms(np.zeros((2, 3)))


@pytest.mark.parametrize("modes", [2, (6, 1), (3, 2), (12, 3)])
def test_max_deflection_is_the_largest_modal_sum_on_the_grid(modes):
    # against the deflection w(x, y) = sum_ij theta_ij sin(i pi x) sin(j pi y) summed
    # directly at every point of the 41 x 41 grid (the unit square)
    nx, ny = mode_shape(modes)
    rng = np.random.default_rng(3)
    theta = rng.standard_normal((5, 2, nx * ny))
    theta[1, 0] = np.nan  # no cycle there: NaN, and no warning (warnings are errors)
    t = np.linspace(0.0, 1.0, 41)
    i, j = np.arange(1, nx + 1), np.arange(1, ny + 1)
    w = sum(theta[..., a * ny + b, None, None]
            * np.sin(np.pi * i[a] * t)[:, None] * np.sin(np.pi * j[b] * t)[None, :]
            for a in range(nx) for b in range(ny))
    want = np.abs(w).max(axis=(-2, -1))
    got = max_deflection(theta, modes)
    assert got.shape == (5, 2) and np.isnan(got[1, 0]) and np.isnan(want[1, 0])
    np.testing.assert_allclose(got, want, rtol=1e-13)
    assert max_deflection(theta[0, 1], modes) == pytest.approx(want[0, 1], rel=1e-13)
