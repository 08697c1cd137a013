"""Laminated plates (classical lamination theory) as an `AbstractPlate`.

References checked here: the Tsai-Pagano invariants of `Qbar` (Jones 1999, sec.
2.9), quasi-isotropic `A` (`A = h [[U1, U4, 0], [U4, U1, 0], [0, 0, U5]]`), the
specially orthotropic Navier stiffness (Whitney 1987, eq. 5.20), a brute-force 2-D
Gauss quadrature of the Galerkin bending energy for an angle ply, the one-ply
isotropic laminate against `Plate` through every consumer, Dowell's two-mode
coalescence for an orthotropic plate, and gradients against central differences.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp
from jaxplate._app.scene import Scene
from jaxplate._physics.laminate import transformed_stiffness

PI = np.pi
T300 = jp.PlyMaterial()
QUASI = (0.0, 45.0, -45.0, 90.0, 90.0, -45.0, 45.0, 0.0)


def _ply(n, t=0.25e-3):
    return (t,) * n


def _isotropic_ply(plate: jp.Plate) -> jp.LaminatedPlate:
    """One ply of an isotropic material: E1 = E2 = E, G12 = E/(2(1 + nu))."""
    e, nu = float(plate.E), float(plate.nu)
    mat = jp.PlyMaterial(E1=e, E2=e, G12=e / (2 * (1 + nu)), nu12=nu, rho=float(plate.rho))
    return jp.LaminatedPlate(a=plate.a, b=plate.b, angles=(0.0,), thicknesses=(plate.h,),
                             material=mat)


def _close(x, y, rtol, atol_rel=0.0):
    x, y = np.asarray(x), np.asarray(y)
    np.testing.assert_allclose(x, y, rtol=rtol, atol=atol_rel * np.abs(y).max())


# --------------------------------------------------------------------------------------
# Ply and laminate stiffness


def _invariants(q):
    """Tsai-Pagano `U1..U5` of `Q` (Jones 1999, eq. 2.97)."""
    q11, q12, q22, q66 = q[..., 0, 0], q[..., 0, 1], q[..., 1, 1], q[..., 2, 2]
    return (
        (3 * q11 + 3 * q22 + 2 * q12 + 4 * q66) / 8,
        (q11 - q22) / 2,
        (q11 + q22 - 2 * q12 - 4 * q66) / 8,
        (q11 + q22 + 6 * q12 - 4 * q66) / 8,
        (q11 + q22 - 2 * q12 + 4 * q66) / 8,
    )


def test_rotation_invariants_of_qbar():
    angles = np.linspace(-90.0, 90.0, 13)
    qb = np.asarray(transformed_stiffness(T300, angles))
    q = np.asarray(T300.reduced_stiffness())
    u1, u2, u3, u4, u5 = _invariants(q)
    b11, b12, b22 = qb[:, 0, 0], qb[:, 0, 1], qb[:, 1, 1]
    b16, b26, b66 = qb[:, 0, 2], qb[:, 1, 2], qb[:, 2, 2]
    # Trace-like invariants do not depend on the angle...
    np.testing.assert_allclose((3 * b11 + 3 * b22 + 2 * b12 + 4 * b66) / 8, u1, rtol=1e-13)
    np.testing.assert_allclose((b11 + b22 + 6 * b12 - 4 * b66) / 8, u4, rtol=1e-13)
    np.testing.assert_allclose((b11 + b22 - 2 * b12 + 4 * b66) / 8, u5, rtol=1e-13)
    # ...and the 2-theta and 4-theta harmonics have the amplitudes U2, U3.
    np.testing.assert_allclose(np.hypot((b11 - b22) / 2, b16 + b26), u2, rtol=1e-12)
    np.testing.assert_allclose(np.hypot((b11 + b22) / 2 - u1, (b16 - b26) / 2), abs(u3),
                               rtol=1e-10)
    # The multiple-angle form (Tsai & Pagano 1968) of every entry.
    th = np.deg2rad(angles)
    c2, c4, s2, s4 = np.cos(2 * th), np.cos(4 * th), np.sin(2 * th), np.sin(4 * th)
    ref = [u1 + u2 * c2 + u3 * c4, u4 - u3 * c4, u1 - u2 * c2 + u3 * c4,
           u2 / 2 * s2 + u3 * s4, u2 / 2 * s2 - u3 * s4, u5 - u3 * c4]
    for got, want in zip([b11, b12, b22, b16, b26, b66], ref):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * u1)
    # 0 degrees is Q itself.
    np.testing.assert_allclose(qb[6], q, rtol=1e-14, atol=1e-14 * u1)


def test_quasi_isotropic_layup_has_isotropic_A_but_not_D():
    t = 0.25e-3
    plate = jp.LaminatedPlate(angles=QUASI, thicknesses=_ply(8, t))
    a = np.asarray(plate.extensional_stiffness())
    u1, u2, _, u4, u5 = _invariants(np.asarray(T300.reduced_stiffness()))
    h = 8 * t
    np.testing.assert_allclose(a, h * np.array([[u1, u4, 0], [u4, u1, 0], [0, 0, u5]]),
                               rtol=1e-12, atol=1e-12 * u1 * h)
    assert abs(a[0, 0] - a[1, 1]) < 1e-12 * a[0, 0]
    np.testing.assert_allclose(a[2, 2], (a[0, 0] - a[0, 1]) / 2, rtol=1e-12)
    # D of a finite stack is not isotropic: the 0 plies sit outermost, and the
    # +45 / -45 plies at different depths leave D16 = D26 = 4 U2 t^3.
    d = np.asarray(plate.bending_stiffness())
    assert d[0, 0] > 3 * d[1, 1]
    np.testing.assert_allclose([d[0, 2], d[1, 2]], 4 * u2 * t**3, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(plate.coupling_stiffness()), 0.0, atol=1e-12 * u1 * t**2)
    assert float(plate.h) == pytest.approx(h, rel=1e-15)
    assert float(plate.mass_per_area) == pytest.approx(1600.0 * h, rel=1e-14)
    assert float(plate.D) == d[0, 0]


def test_cross_ply_is_specially_orthotropic_and_matches_navier():
    t = 0.5e-3
    plate = jp.LaminatedPlate(a=0.6, b=0.35, angles=(0.0, 90.0, 90.0, 0.0),
                              thicknesses=_ply(4, t))
    d = np.asarray(plate.bending_stiffness())
    a = np.asarray(plate.extensional_stiffness())
    assert abs(d[0, 2]) < 1e-14 * d[0, 0] and abs(d[1, 2]) < 1e-14 * d[0, 0]
    assert abs(a[0, 2]) < 1e-14 * a[0, 0] and abs(a[1, 2]) < 1e-14 * a[0, 0]
    # D by hand: 0 plies at |z| in [t, 2t], 90 plies at |z| < t.
    q = np.asarray(T300.reduced_stiffness())
    w_out, w_in = 2 * (8 - 1) * t**3 / 3, 2 * t**3 / 3
    np.testing.assert_allclose(d[0, 0], q[0, 0] * w_out + q[1, 1] * w_in, rtol=1e-13)
    np.testing.assert_allclose(d[1, 1], q[1, 1] * w_out + q[0, 0] * w_in, rtol=1e-13)
    modes = (3, 2)
    k = np.asarray(plate.stiffness_matrix(modes))
    i, j = np.meshgrid(np.arange(1, 4), np.arange(1, 3), indexing="ij")
    ia, jb = i.ravel() / 0.6, j.ravel() / 0.35
    navier = PI**4 * 0.6 * 0.35 / 4 * (
        d[0, 0] * ia**4 + 2 * (d[0, 1] + 2 * d[2, 2]) * ia**2 * jb**2 + d[1, 1] * jb**4
    )
    np.testing.assert_allclose(np.diag(k), navier, rtol=1e-13)
    np.testing.assert_allclose(k - np.diag(np.diag(k)), 0.0, atol=1e-13 * navier.max())
    np.testing.assert_allclose(np.asarray(plate.mass_matrix(modes)),
                               1600.0 * 4 * t * 0.6 * 0.35 / 4 * np.eye(6), rtol=1e-14)


def _quadrature_stiffness(d, a, b, n, q=48):
    """`int kappa_p^T D kappa_q dA`, `kappa = (w_xx, w_yy, 2 w_xy)`, by 2-D
    Gauss-Legendre quadrature of the sine modes (numpy, no jaxplate matrices)."""
    xg, wg = np.polynomial.legendre.leggauss(q)
    x, wx = 0.5 * a * (xg + 1), 0.5 * a * wg
    y, wy = 0.5 * b * (xg + 1), 0.5 * b * wg
    m = np.arange(1, n + 1)[:, None]
    al, be = m * PI / a, m * PI / b
    sx, cx = np.sin(al * x), np.cos(al * x)  # (mode, point)
    sy, cy = np.sin(be * y), np.cos(be * y)
    # curvatures on the grid, modes flattened (i, j) -> (i-1) n + (j-1)
    wxx = -np.einsum("ix,jy->ijxy", al**2 * sx, sy).reshape(n * n, q, q)
    wyy = -np.einsum("ix,jy->ijxy", sx, be**2 * sy).reshape(n * n, q, q)
    wxy2 = 2 * np.einsum("ix,jy->ijxy", al * cx, be * cy).reshape(n * n, q, q)
    kap = np.stack([wxx, wyy, wxy2])  # (3, N, q, q)
    w = wx[:, None] * wy[None, :]
    return np.einsum("rpxy,rs,sqxy,xy->pq", kap, d, kap, w)


def test_angle_ply_galerkin_energy_and_rayleigh_ritz_convergence():
    plate = jp.LaminatedPlate(a=0.5, b=0.4, angles=(45.0, -45.0, -45.0, 45.0),
                              thicknesses=_ply(4, 0.5e-3))
    d = np.asarray(plate.bending_stiffness())
    assert abs(d[0, 2]) > 0.3 * d[0, 1]  # bend-twist coupling present
    k = np.asarray(plate.stiffness_matrix(4))
    ref = _quadrature_stiffness(d, 0.5, 0.4, 4)
    np.testing.assert_allclose(k, ref, rtol=1e-11, atol=1e-12 * np.abs(ref).max())
    assert np.abs(k - np.diag(np.diag(k))).max() > 0.05 * np.abs(k).max()
    # Rayleigh-Ritz: nested bases give non-increasing frequencies, converging.
    def first_frequency(n):
        kn, mn = (np.asarray(x) for x in (plate.stiffness_matrix(n), plate.mass_matrix(n)))
        return np.sqrt(np.linalg.eigvalsh(np.linalg.solve(mn, kn))[0])

    first = [first_frequency(n) for n in range(1, 7)]
    steps = -np.diff(first)
    assert np.all(steps > 0), first
    assert steps[-1] < 0.2 * steps[0]
    # The specially orthotropic (D16 = D26 = 0) one-term value is an upper bound too.
    assert first[-1] < first[0]
    # The model's frequencies are those of the quadrature matrices.
    m = np.asarray(plate.mass_matrix(4))
    ref_w = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(m, ref)).real))
    _close(jp.build(jp.Design(plate=plate), 4).natural_frequencies(), ref_w, rtol=1e-11)
    assert first[3] == pytest.approx(ref_w[0], rel=1e-11)


# --------------------------------------------------------------------------------------
# One isotropic ply is the isotropic Plate, through every consumer


PLATE = jp.Plate(a=0.5, b=0.4, h=2e-3, E=7e10, nu=0.3, rho=2700.0)


def test_single_isotropic_ply_reproduces_plate_matrices():
    lam = _isotropic_ply(PLATE)
    for modes in (3, (4, 2)):
        _close(lam.mass_matrix(modes), PLATE.mass_matrix(modes), rtol=1e-14)
        _close(lam.stiffness_matrix(modes), PLATE.stiffness_matrix(modes), rtol=1e-12,
               atol_rel=1e-14)
        _close(jp.structural_damping(lam, modes, 0.03),
               jp.structural_damping(PLATE, modes, 0.03), rtol=1e-10, atol_rel=1e-13)
    _close(lam.membrane_stiffness(), PLATE.membrane_stiffness(), rtol=1e-13, atol_rel=1e-16)
    assert float(lam.D) == pytest.approx(float(PLATE.D), rel=1e-13)
    for name in ("h", "mass_per_area", "a", "b"):
        assert float(getattr(lam, name)) == pytest.approx(float(getattr(PLATE, name)), rel=1e-15)


def test_single_isotropic_ply_reproduces_plate_models():
    lam = _isotropic_ply(PLATE)
    fluid = jp.PotentialFlow(circulation_modes=5)
    m_lam = jp.build(jp.Design(plate=lam, fluid=fluid, damping_ratio=0.01), 3)
    m_iso = jp.build(jp.Design(plate=PLATE, fluid=fluid, damping_ratio=0.01), 3)
    _close(m_lam.natural_frequencies(), m_iso.natural_frequencies(), rtol=1e-12)
    _close(m_lam.divergence_speeds()[:3], m_iso.divergence_speeds()[:3], rtol=1e-11)
    _close(m_lam.dry_frequencies(), m_iso.dry_frequencies(), rtol=1e-12)
    assert float(m_lam.reference_frequency) == pytest.approx(float(m_iso.reference_frequency),
                                                             rel=1e-13)
    _close(m_lam.damping, m_iso.damping, rtol=1e-10, atol_rel=1e-13)
    # Piston theory: the two-mode coalescence, Dowell's 63 pi^4 / 16 on the square.
    square = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
    piston = jp.PistonTheory(mach=2.0, aerodynamic_damping=False)
    lams = [_onset(p, piston, 2, 200.0, 600.0) for p in (square, _isotropic_ply(square))]
    assert lams[0] == pytest.approx(63 * PI**4 / 16, rel=1e-8)
    assert lams[1] == pytest.approx(lams[0], rel=1e-9)


def _onset(plate, fluid, modes, lam_lo, lam_hi):
    """`lambda = rho V^2 a^3 / (beta D)` of the first transition on `[lam_lo, lam_hi]`."""
    model = jp.build(jp.Design(plate=plate, fluid=fluid), modes)
    smap = jp.stability_map(model, float(fluid.speed_for_lambda(plate, lam_hi)),
                            v_min=float(fluid.speed_for_lambda(plate, lam_lo)), num=5)
    t = smap.transitions[0]
    assert t.kind == "coalescence_flutter"
    return float(fluid.dynamic_pressure_parameter(plate, t.speed))


@pytest.mark.parametrize("edges", ["movable", "immovable"])
def test_single_isotropic_ply_reproduces_plate_vonkarman(edges):
    lam = _isotropic_ply(PLATE)
    t_lam = jp.vonkarman_terms(lam, 2, edges=edges, method="dense")
    t_iso = jp.vonkarman_terms(PLATE, 2, edges=edges, method="dense")
    _close(t_lam.cubic_tensor, t_iso.cubic_tensor, rtol=1e-11, atol_rel=1e-13)
    theta = 1e-3 * np.array([1.0, -0.4, 0.3, 0.7, 0.2, -0.5]).reshape(3, 2)
    _close(jp.vonkarman_force(lam, theta, edges=edges),
           jp.vonkarman_force(PLATE, theta, edges=edges), rtol=1e-11, atol_rel=1e-13)
    if edges == "movable":  # shell terms (movable edges only)
        kw = dict(curvature=(0.8, -0.3), method="dense")
        s_lam, s_iso = jp.vonkarman_terms(lam, 2, **kw), jp.vonkarman_terms(PLATE, 2, **kw)
        _close(s_lam.quadratic_tensor, s_iso.quadratic_tensor, rtol=1e-11, atol_rel=1e-13)
        _close(s_lam.linear, s_iso.linear, rtol=1e-12, atol_rel=1e-14)
        _close(jp.build(jp.Design(plate=lam, curvature=(0.8, -0.3)), 2).stiffness,
               jp.build(jp.Design(plate=PLATE, curvature=(0.8, -0.3)), 2).stiffness,
               rtol=1e-12, atol_rel=1e-14)


# --------------------------------------------------------------------------------------
# Orthotropic closed forms through the consumers


CROSS = jp.LaminatedPlate(a=0.5, b=0.4, angles=(0.0, 90.0, 90.0, 0.0), thicknesses=_ply(4, 0.5e-3))


@pytest.mark.parametrize("edges", ["movable", "immovable"])
def test_orthotropic_single_mode_von_karman_closed_form(edges):
    # w = theta sin sin: S_c = theta^2 al^2 be^2 (cos 2 al x + cos 2 be y)/2, so
    # R_11 = (a b/4)(pi^4/16)(1/(a*22 b^4) + 1/(a*11 a^4)) theta^3, a* = inv(A);
    # immovable edges add (a b/4)(Nx al^2 + Ny be^2) theta, N = A (ex, ey).
    a, b, theta = 0.5, 0.4, 1.3e-3
    am = np.asarray(CROSS.membrane_stiffness())
    ainv = np.linalg.inv(am)
    ref = a * b / 4 * PI**4 / 16 * (1 / (ainv[1, 1] * b**4) + 1 / (ainv[0, 0] * a**4)) * theta**3
    if edges == "immovable":
        al, be = PI / a, PI / b
        ex, ey = theta**2 * al**2 / 8, theta**2 * be**2 / 8
        nx, ny = am[0, 0] * ex + am[0, 1] * ey, am[0, 1] * ex + am[1, 1] * ey
        ref += a * b / 4 * (nx * al**2 + ny * be**2) * theta
    for method in ("dense", "matrix_free"):
        r = jp.vonkarman_force(CROSS, jnp.full((1, 1), theta), edges=edges, method=method)
        assert float(r[0, 0]) == pytest.approx(ref, rel=1e-12)
    # More modes: dense and matrix-free agree and R is the gradient of U.
    terms = jp.vonkarman_terms(CROSS, (3, 2), edges=edges, method="dense")
    mf = jp.vonkarman_terms(CROSS, (3, 2), edges=edges, method="matrix_free")
    q = 1e-3 * np.array([1.0, 0.3, -0.5, 0.2, 0.4, -0.1])
    _close(terms(q), mf(q), rtol=1e-11, atol_rel=1e-13)
    _close(jax.grad(terms.potential)(q), terms(q), rtol=1e-11, atol_rel=1e-13)


def test_orthotropic_two_mode_coalescence_closed_form():
    # Two chordwise modes (spanwise 1): lambda_cr = (3/16)(k2 - k1) with
    # k_m = pi^4 (D11 m^4 + 2 H m^2 r^2 + D22 r^4) / D11, H = D12 + 2 D66, r = a/b,
    # lambda = rho V^2 a^3 / (beta D11) (Dowell 1975, the two-mode solution).
    d = np.asarray(CROSS.bending_stiffness())
    r, h = 0.5 / 0.4, d[0, 1] + 2 * d[2, 2]
    ref = 3 / 16 * PI**4 * (15 * d[0, 0] + 6 * h * r**2) / d[0, 0]
    piston = jp.PistonTheory(mach=2.0, aerodynamic_damping=False)
    assert _onset(CROSS, piston, (2, 1), 0.5 * ref, 1.5 * ref) == pytest.approx(ref, rel=1e-8)


def test_unbalanced_membrane_warns_in_von_karman_terms():
    off = jp.LaminatedPlate(angles=(30.0, 30.0), thicknesses=_ply(2))
    with pytest.warns(UserWarning, match="balanced layup"):
        jp.vonkarman_terms(off, 2)
    # The linear model (bending only) is fine with A16 != 0: no warning.
    jp.build(jp.Design(plate=off), 2)


# --------------------------------------------------------------------------------------
# Gradients


ANGLE_PLY = dict(a=0.5, b=0.45, material=T300)


def _laminate(angles, thicknesses):
    return jp.LaminatedPlate(angles=angles, thicknesses=thicknesses, **ANGLE_PLY)


def _symmetric(v):
    """A symmetric stack from its bottom half."""
    v = jnp.asarray(v)
    return jnp.concatenate([v, v[::-1]])


def _first_frequency(half_angles, half_t):
    plate = _laminate(_symmetric(half_angles), _symmetric(half_t))
    return jp.build(jp.Design(plate=plate), 3).natural_frequencies()[0]


def _divergence(half_angles, half_t):
    plate = _laminate(_symmetric(half_angles), _symmetric(half_t))
    fluid = jp.PotentialFlow(circulation_modes=5)
    return jp.build(jp.Design(plate=plate, fluid=fluid), 3).divergence_speeds()[0]


@pytest.mark.parametrize("f", [_first_frequency, _divergence])
def test_gradients_against_central_differences(f):
    angles, t = jnp.array([30.0, -50.0]), jnp.array([0.4e-3, 0.6e-3])
    ga, gt = jax.grad(f, argnums=(0, 1))(angles, t)
    f = jax.jit(f)  # one compilation for the eight evaluations
    for k in range(2):
        e = np.zeros(2)
        e[k] = 1.0
        ha, ht = 1e-3, 1e-3 * float(t[k])
        fd_a = (f(angles + ha * e, t) - f(angles - ha * e, t)) / (2 * ha)
        fd_t = (f(angles, t + ht * e) - f(angles, t - ht * e)) / (2 * ht)
        np.testing.assert_allclose(ga[k], fd_a, rtol=2e-6)
        np.testing.assert_allclose(gt[k], fd_t, rtol=2e-6)
    assert np.all(np.abs(ga) > 0) and np.all(np.abs(gt) > 0)


def test_single_ply_gradients_are_symmetric_and_sum_to_the_pair():
    # At a symmetric stack B's effect is second order, so the derivative with
    # respect to one ply is well defined; a ply and its mirror share it.
    angles, t = jnp.array([30.0, -50.0, -50.0, 30.0]), jnp.array([0.4e-3, 0.6e-3, 0.6e-3, 0.4e-3])

    def f(angles):
        return jp.build(jp.Design(plate=_laminate(angles, t)), 3).natural_frequencies()[0]

    g = np.asarray(jax.grad(f)(angles))
    np.testing.assert_allclose(g, g[::-1], rtol=1e-10)
    g_half = jax.grad(_first_frequency)(angles[:2], t[:2])
    np.testing.assert_allclose(g[:2] + g[2:][::-1], g_half, rtol=1e-10)
    # The Design of derivatives names them as the plate does.
    dd = eqx.filter_grad(lambda d: jp.build(d, 3).natural_frequencies()[0])(
        jp.Design(plate=_laminate(angles, t)))
    p = dd.parameters()
    assert p["angle_1"] == pytest.approx(g[0], rel=1e-10)
    assert list(p)[:8] == [f"angle_{k}" for k in range(1, 5)] + [
        f"thickness_{k}" for k in range(1, 5)]
    assert list(p)[8:] == ["E1", "E2", "G12", "nu12", "rho", "a", "b"]


def test_isotropic_parameters_keep_their_names_and_order():
    assert list(jp.Design(plate=PLATE).parameters()) == ["h", "a", "b", "E", "nu", "rho"]


# --------------------------------------------------------------------------------------
# Per-ply materials, scenes, errors


def test_per_ply_materials_broadcast():
    glass = dict(E1=38.6e9, E2=8.27e9, G12=4.14e9, nu12=0.26, rho=1800.0)
    mixed = jp.PlyMaterial(**{k: jnp.array([float(getattr(T300, k)), glass[k], glass[k],
                                            float(getattr(T300, k))]) for k in glass})
    plate = jp.LaminatedPlate(angles=(0.0, 90.0, 90.0, 0.0), thicknesses=_ply(4), material=mixed)
    t = 0.25e-3
    q_c, q_g = (np.asarray(m.reduced_stiffness()) for m in (T300, jp.PlyMaterial(**glass)))
    w_out, w_in = 2 * 7 * t**3 / 3, 2 * t**3 / 3
    np.testing.assert_allclose(float(plate.D), q_c[0, 0] * w_out + q_g[1, 1] * w_in, rtol=1e-13)
    assert float(plate.mass_per_area) == pytest.approx(2 * t * 1600.0 + 2 * t * 1800.0, rel=1e-14)
    assert "E1_3" in plate.parameters()


def test_scene_laminate_and_variable_thickness_forms():
    lam = {"a": 0.5, "b": 0.4, "laminate": {"angles": [0, 90, 90, 0],
                                            "thicknesses": [5e-4] * 4,
                                            "material": {"E1": 1.4e11}}}
    scene = Scene(plate=lam, fluid=None, analyses=("linear",))
    plate = scene.design.plate
    assert isinstance(plate, jp.LaminatedPlate) and float(plate.material.E1) == 1.4e11
    assert float(plate.material.E2) == float(T300.E2)
    again = Scene.from_dict(scene.to_dict())
    assert again.inputs()["plate"]["laminate"]["angles"] == [0.0, 90.0, 90.0, 0.0]
    vt = Scene(plate={"h": 0.01, "thickness_coefficients": [[0.0], [0.1]]}, fluid=None,
               analyses=("linear",))
    assert type(vt.design.plate).__name__ == "VariableThicknessPlate"
    assert vt.inputs()["plate"]["thickness_coefficients"] == [[0.0], [0.1]]
    with pytest.raises(ValueError, match=r"plate` has unknown keys \['h'\]"):
        Scene(plate={**lam, "h": 0.01}, fluid=None)
    with pytest.raises(ValueError, match="needs \\['thicknesses'\\]"):
        Scene(plate={"laminate": {"angles": [0.0]}}, fluid=None)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(angles=(0.0, 0.0), thicknesses=(1e-3, -1e-3)), "thicknesses"),
        (dict(angles=(0.0, 90.0, 0.0), thicknesses=(1e-3, 1e-3)), "one thickness per ply"),
        (dict(angles=(0.0, 45.0), thicknesses=(1e-3, 1e-3)), "symmetric layup"),
        (dict(angles=(0.0, 90.0, 0.0), thicknesses=(1e-3, 1e-3, 2e-3)), "symmetric layup"),
        (dict(angles=(), thicknesses=()), "angles"),
        (dict(angles=(0.0, float("nan")), thicknesses=(1e-3, 1e-3)), "angles"),
        (dict(a=-0.5), "`a`"),
        (dict(material="T300"), "PlyMaterial"),
        (dict(angles=(0.0, 0.0), thicknesses=(1e-3, 1e-3),
              material=jp.PlyMaterial(E1=jnp.ones(3) * 1e11)), "material.E1"),
    ],
)
def test_bad_laminates_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        jp.LaminatedPlate(**kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [(dict(E1=-1.0), "E1"), (dict(G12=0.0), "G12"), (dict(nu12=5.0), "nu12"),
     (dict(rho=float("inf")), "rho"), (dict(E2="1e9"), "E2")],
)
def test_bad_materials_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        jp.PlyMaterial(**kwargs)


def test_traced_unsymmetric_stack_raises_at_run_time():
    def f(angles):
        plate = jp.LaminatedPlate(angles=angles, thicknesses=_ply(2))
        return jp.build(jp.Design(plate=plate), 2).natural_frequencies()[0]

    assert np.isfinite(float(jax.jit(f)(jnp.array([10.0, 10.0]))))
    with pytest.raises(Exception, match="unsymmetric"):
        jax.block_until_ready(jax.jit(f)(jnp.array([0.0, 45.0])))


def test_buckling_check_of_a_coupled_stiffness():
    # With D16 != 0 Ks is full: the buckling factor is the generalised eigenvalue of
    # Ks x = f (-Kg) x, not a ratio of diagonals.
    plate = jp.LaminatedPlate(angles=(45.0, -45.0, -45.0, 45.0), thicknesses=_ply(4))
    ks = np.asarray(plate.stiffness_matrix(3))
    kg = np.asarray(jp.geometric_stiffness(plate, 3, -1.0, 0.0))  # Nx = -1 N/m
    f = 1.0 / np.max(np.linalg.eigvals(np.linalg.solve(ks, -kg)).real)
    diag = np.min(np.diag(ks) / -np.diag(kg))
    assert f < 0.99 * diag  # the coupling lowers the buckling load
    jp.build(jp.Design(plate=plate, inplane_loads=(-0.99 * f, 0.0)), 3)
    with pytest.raises(ValueError, match=f"buckles at \\(-{f:.6g}, -?0\\) N/m"):
        jp.build(jp.Design(plate=plate, inplane_loads=(-1.01 * f, 0.0)), 3)


def test_modal_damping_of_a_general_plate_and_its_gradient_at_repeated_frequencies():
    # On the square, modes (1,2) and (2,1) have equal dry frequencies: the scalar
    # ratio's C = 2 zeta Ms (Ms^-1 Ks)^(1/2) is still differentiable, and for one
    # isotropic ply it is the Plate's diagonal closed form, value and derivative.
    square = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
    weights = np.random.default_rng(1).standard_normal((9, 9))

    def f(h, as_laminate):
        plate = eqx.tree_at(lambda p: p.h, square, h)
        plate = _isotropic_ply(plate) if as_laminate else plate
        return jnp.sum(jp.structural_damping(plate, 3, 0.02) * weights)

    g_lam = jax.grad(f)(1e-3, True)
    assert np.isfinite(g_lam)
    assert float(g_lam) == pytest.approx(float(jax.grad(f)(1e-3, False)), rel=1e-9)
    # Per-mode ratios (ascending dry modes) on a coupled plate: C X = Ms X diag(2 zeta w).
    plate = jp.LaminatedPlate(angles=(45.0, -45.0, -45.0, 45.0), thicknesses=_ply(4))
    zeta = np.linspace(0.01, 0.05, 9)
    c = np.asarray(jp.structural_damping(plate, 3, zeta))
    m, k = (np.asarray(x) for x in (plate.mass_matrix(3), plate.stiffness_matrix(3)))
    w2, x = np.linalg.eigh(np.linalg.solve(np.linalg.cholesky(m), np.linalg.solve(
        np.linalg.cholesky(m), k).T))
    x = np.linalg.solve(np.linalg.cholesky(m).T, x)
    _close(c @ x, m @ x * (2 * zeta * np.sqrt(w2))[None, :], rtol=1e-9, atol_rel=1e-11)
    _close(jp.structural_damping(plate, 3, 0.03), jp.structural_damping(plate, 3, np.full(9, 0.03)),
           rtol=1e-10, atol_rel=1e-12)
