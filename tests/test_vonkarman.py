"""von Karman membrane terms: closed forms, independent quadrature, invariants."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplate._physics.plate import Plate
from jaxplate._physics.vonkarman import (
    DenseVonKarmanTerms,
    MatrixFreeVonKarmanTerms,
    VonKarmanTerms,
    vonkarman_force,
    vonkarman_terms,
)
from jaxplate._physics.vonkarman.base import immovable_forces

METHODS = ("dense", "matrix_free")


def _rel(x, y):
    x, y = np.asarray(x), np.asarray(y)
    return np.max(np.abs(x - y)) / np.max(np.abs(y))


def _theta(ns, seed=0, scale=1e-2):
    return np.random.default_rng(seed).normal(size=(ns, ns)) * scale


# --------------------------------------------------------------------------
# Independent reference: numpy, Gauss-Legendre quadrature of the defining
# integrals (no grid transforms, no trigonometric product tables).


class _Reference:
    """`R_nm = -int int (L(F, w) + ...) psi_nm` by Gauss-Legendre quadrature."""

    def __init__(self, a, b, h, E, nu, ns, nq=72):
        self.a, self.b, self.h, self.E, self.nu, self.ns = a, b, h, E, nu, ns
        gx, gw = np.polynomial.legendre.leggauss(nq)
        self.x, self.wx = a * (gx + 1) / 2, a * gw / 2
        self.y, self.wy = b * (gx + 1) / 2, b * gw / 2
        self.X, self.Y = np.meshgrid(self.x, self.y, indexing="ij")
        self.W = self.wx[:, None] * self.wy[None, :]

    def integrate(self, f):
        return np.sum(self.W * f)

    def modes(self, m, n):
        """psi and derivatives of mode (m, n) on the quadrature grid."""
        ax, by = m * np.pi / self.a, n * np.pi / self.b
        sx, cx = np.sin(ax * self.X), np.cos(ax * self.X)
        sy, cy = np.sin(by * self.Y), np.cos(by * self.Y)
        return {
            "f": sx * sy,
            "x": ax * cx * sy,
            "y": by * sx * cy,
            "xx": -(ax**2) * sx * sy,
            "yy": -(by**2) * sx * sy,
            "xy": ax * by * cx * cy,
        }

    def field(self, theta):
        out = {k: 0.0 for k in ("f", "x", "y", "xx", "yy", "xy")}
        for i in range(self.ns):
            for j in range(self.ns):
                md = self.modes(i + 1, j + 1)
                for k in out:
                    out[k] = out[k] + theta[i, j] * md[k]
        return out

    def stress_cosine(self, source):
        """Cosine-series F with lap^2 F = E h source, by quadrature projection."""
        F = {k: 0.0 for k in ("f", "xx", "yy", "xy")}
        for p in range(2 * self.ns + 1):
            for q in range(2 * self.ns + 1):
                if p == q == 0:
                    continue
                kp, kq = p * np.pi / self.a, q * np.pi / self.b
                cc = np.cos(kp * self.X) * np.cos(kq * self.Y)
                norm = self.a * self.b / 4 * (2 if p == 0 else 1) * (2 if q == 0 else 1)
                fpq = self.E * self.h * self.integrate(source * cc) / norm
                fpq /= (kp**2 + kq**2) ** 2
                F["f"] = F["f"] + fpq * cc
                F["xx"] = F["xx"] - kp**2 * fpq * cc
                F["yy"] = F["yy"] - kq**2 * fpq * cc
                F["xy"] = F["xy"] + kp * kq * fpq * (np.sin(kp * self.X) * np.sin(kq * self.Y))
        return F

    def stress_sine(self, source):
        """Sine-series (Navier) F with lap^2 F = E h source, by projection."""
        F = {k: 0.0 for k in ("f", "xx", "yy", "xy")}
        for m in range(1, self.ns + 1):
            for n in range(1, self.ns + 1):
                md = self.modes(m, n)
                k2 = (m * np.pi / self.a) ** 2 + (n * np.pi / self.b) ** 2
                c = self.E * self.h * self.integrate(source * md["f"])
                c /= self.a * self.b / 4 * k2**2
                for k in F:
                    F[k] = F[k] + c * md[k]
        return F

    def immovable_forces(self, w, F):
        """Nx, Ny that make the mean of u_x and v_y vanish (2x2 solve)."""
        eh, nu, ab = self.E * self.h, self.nu, self.a * self.b
        # int int eps_x = int int w_x^2/2, eps_x = (F_yy + Nx - nu (F_xx + Ny))/(E h)
        rx = self.integrate(w["x"] ** 2 / 2) - self.integrate(F["yy"] - nu * F["xx"]) / eh
        ry = self.integrate(w["y"] ** 2 / 2) - self.integrate(F["xx"] - nu * F["yy"]) / eh
        A = np.array([[1.0, -nu], [-nu, 1.0]]) * ab / eh
        return np.linalg.solve(A, [rx, ry])

    def force(self, theta, edges="movable", k=(0.0, 0.0), shell_form="conservative"):
        kx, ky = k
        w = self.field(theta)
        sc = w["xy"] ** 2 - w["xx"] * w["yy"]
        Fc = self.stress_cosine(sc)
        Fs = self.stress_sine(-kx * w["yy"] - ky * w["xx"])
        F = {key: Fc[key] + Fs[key] for key in Fc}
        if edges == "immovable":
            nx, ny = self.immovable_forces(w, F)
            F["yy"] = F["yy"] + nx
            F["xx"] = F["xx"] + ny
        L = F["yy"] * w["xx"] - 2 * F["xy"] * w["xy"] + F["xx"] * w["yy"]
        if shell_form == "literal":
            load = L + kx * F["yy"] + ky * F["xx"]
        else:
            load = L + kx * Fs["yy"] + ky * Fs["xx"]
        R = np.zeros((self.ns, self.ns))
        for m in range(1, self.ns + 1):
            for n in range(1, self.ns + 1):
                psi = self.modes(m, n)["f"]
                R[m - 1, n - 1] = -self.integrate(load * psi)
                if shell_form != "literal":
                    k2 = (m * np.pi / self.a) ** 2 + (n * np.pi / self.b) ** 2
                    c = kx * (n * np.pi / self.b) ** 2 + ky * (m * np.pi / self.a) ** 2
                    R[m - 1, n - 1] += self.E * self.h * c / k2**2 * self.integrate(sc * psi)
        return R


PLATE = Plate(a=0.7, b=0.4, h=0.01, E=2e11, nu=0.3, rho=7800.0)


def _reference(plate, ns, nq=72):
    return _Reference(*(float(getattr(plate, f)) for f in ("a", "b", "h", "E", "nu")), ns, nq=nq)


# --------------------------------------------------------------------------
# Closed forms


@pytest.mark.parametrize(
    "method, ab",
    [("matrix_free", (0.5, 0.5)), ("matrix_free", (0.7, 0.4)), ("dense", (0.7, 0.4))],
)
def test_single_mode_closed_form(method, ab):
    a, b = ab
    plate = Plate(a=a, b=b, h=0.01)
    t = 3e-3
    theta = np.zeros((4, 4))
    theta[0, 0] = t
    R = np.asarray(vonkarman_force(plate, theta, method=method))
    c = (a * b / 4) * (2e11 * 0.01 * np.pi**4 / 16) * t**3
    expect = np.zeros((4, 4))
    expect[0, 0] = c * (1 / a**4 + 1 / b**4)
    # derived: F = E h t^2 pi^4/32 (cos(2 pi x/a)/(a^2 b^2) ... ), so
    # R_13 = -c / a^4, R_31 = -c / b^4 and nothing else
    expect[0, 2] = -c / a**4
    expect[2, 0] = -c / b**4
    np.testing.assert_allclose(R, expect, rtol=0, atol=1e-13 * abs(expect[0, 0]))


@pytest.mark.parametrize(
    "method, ab",
    [("matrix_free", (0.5, 0.5)), ("matrix_free", (0.9, 0.3)), ("dense", (0.9, 0.3))],
)
def test_immovable_single_mode_coefficient(method, ab):
    # Duffing form th'' + w0^2 (th + c (th/h)^2 th) = 0 with (derived, the form
    # of Chu & Herrmann 1956): c = (3/4)((3 - nu^2)(1 + l^4) + 4 nu l^2)/(1 + l^2)^2
    a, b = ab
    nu, h = 0.3, 0.01
    plate = Plate(a=a, b=b, h=h, nu=nu)
    theta = np.zeros((2, 2))
    theta[0, 0] = 2e-3
    R = vonkarman_force(plate, theta, edges="immovable", method=method)[0, 0]
    k4 = (np.pi**2 * (1 / a**2 + 1 / b**2)) ** 2
    lin = float(plate.D) * k4 * (a * b / 4)
    lam = a / b
    c = 0.75 * ((3 - nu**2) * (1 + lam**4) + 4 * nu * lam**2) / (1 + lam**2) ** 2
    expect = lin * c * theta[0, 0] ** 3 / h**2
    np.testing.assert_allclose(R, expect, rtol=1e-13)
    movable = vonkarman_force(plate, theta, method=method)[0, 0]
    assert R > 1.5 * movable  # immovable edges stiffen


@pytest.mark.parametrize("method", METHODS)
def test_shell_linear_closed_form(method):
    kx, ky = 0.8, -0.3
    terms = vonkarman_terms(PLATE, 3, curvature=(kx, ky), method=method)
    a, b = 0.7, 0.4
    eh = 2e11 * 0.01
    diag = []
    for m in range(1, 4):
        for n in range(1, 4):
            al, be = m * np.pi / a, n * np.pi / b
            diag.append(a * b / 4 * eh * (kx * be**2 + ky * al**2) ** 2 / (al**2 + be**2) ** 2)
    np.testing.assert_allclose(terms.linear, np.diag(diag), rtol=1e-13, atol=0)
    # frequency of the shallow shell with shear-diaphragm edges (Navier
    # solution, Leissa 1973, NASA SP-288, shallow shells): rho h w^2 = D k^4 + E h c^2/k^4
    mass = float(PLATE.mass_per_area) * a * b / 4
    w2 = (
        float(PLATE.D) * PLATE.wavenumbers_squared(3) ** 2 * a * b / 4 + np.diag(terms.linear)
    ) / mass
    al, be = np.pi / a, 2 * np.pi / b
    k2 = al**2 + be**2
    w2_12 = (float(PLATE.D) * k2**2 + eh * (kx * be**2 + ky * al**2) ** 2 / k2**2) / float(
        PLATE.mass_per_area
    )
    np.testing.assert_allclose(w2[1], w2_12, rtol=1e-13)
    assert w2[1] > float(PLATE.dry_frequencies(3)[1]) ** 2  # curvature stiffens


# --------------------------------------------------------------------------
# Independent quadrature


@pytest.mark.parametrize(
    "method, edges, k",
    [
        ("matrix_free", "movable", (0.0, 0.0)),
        ("matrix_free", "immovable", (0.0, 0.0)),
        ("matrix_free", "movable", (1.1, 0.6)),
        ("dense", "movable", (1.1, 0.6)),
    ],
)
def test_against_quadrature(method, edges, k):
    ns = 3
    theta = _theta(ns, seed=1)
    R = vonkarman_force(PLATE, theta, edges=edges, curvature=k, method=method)
    ref = _reference(PLATE, ns).force(theta, edges=edges, k=k)
    assert _rel(R, ref) < 1e-12


def test_immovable_forces_and_straight_edges():
    ns = 3
    theta = _theta(ns, seed=2)
    ref = _reference(PLATE, ns)
    w = ref.field(theta)
    F = ref.stress_cosine(w["xy"] ** 2 - w["xx"] * w["yy"])
    nx_ref, ny_ref = ref.immovable_forces(w, F)
    nx, ny = immovable_forces(PLATE, jnp.asarray(theta))
    np.testing.assert_allclose([nx, ny], [nx_ref, ny_ref], rtol=1e-12)
    # the edges stay straight: u(a, y) - u(0, y) = int_0^a u_x dx = 0 for every y,
    # u_x = (F_yy + Nx - nu (F_xx + Ny))/(E h) - w_x^2/2
    eh, nu = 2e11 * 0.01, 0.3
    ux = (F["yy"] + nx - nu * (F["xx"] + ny)) / eh - w["x"] ** 2 / 2
    vy = (F["xx"] + ny - nu * (F["yy"] + nx)) / eh - w["y"] ** 2 / 2
    du = np.sum(ref.wx[:, None] * ux, axis=0)  # as a function of y
    dv = np.sum(ref.wy[None, :] * vy, axis=1)  # as a function of x
    scale = np.sum(ref.wx[:, None] * w["x"] ** 2 / 2, axis=0).max()
    assert np.max(np.abs(du)) < 1e-12 * scale
    assert np.max(np.abs(dv)) < 1e-12 * scale


def test_literal_shell_strong_form_is_not_conservative():
    # Why jaxplate uses the reciprocal form: pairing the cosine F_c with sine
    # modes in kx F_yy + ky F_xx leaves a non-symmetric quadratic Jacobian.
    ns, k = 2, (1.1, 0.6)
    ref = _reference(PLATE, ns, nq=40)
    n = ns * ns

    def quad(th, form):
        th = th.reshape(ns, ns)
        f = ref.force(th, k=k, shell_form=form)
        g = ref.force(-th, k=k, shell_form=form)
        return ((f + g) / 2).ravel()  # even part: the quadratic force

    theta = _theta(ns, seed=3).ravel()

    def jac(form):
        # the quadratic force is bilinear: J e_b = 2 Q(theta, e_b), exact by polarisation
        cols = []
        for bidx in range(n):
            e = np.zeros(n)
            e[bidx] = 1e-2
            cols.append((quad(theta + e, form) - quad(theta - e, form)) / (2 * 1e-2))
        return np.stack(cols, axis=1)

    jl, jc = jac("literal"), jac("conservative")
    asym = lambda j: np.max(np.abs(j - j.T)) / np.max(np.abs(j))  # noqa: E731
    assert asym(jc) < 1e-10
    assert asym(jl) > 1e-2


# --------------------------------------------------------------------------
# Invariants and agreement


@pytest.mark.parametrize(
    "ns, ab, edges, k",
    [
        (2, (0.7, 0.4), "immovable", (0.0, 0.0)),
        (3, (0.5, 0.5), "movable", (0.0, 0.0)),
        (4, (0.3, 0.8), "movable", (0.4, 2.0)),
        (5, (0.7, 0.4), "movable", (0.0, 0.0)),
    ],
)
def test_dense_matches_matrix_free(ns, ab, edges, k):
    plate = Plate(a=ab[0], b=ab[1], h=0.01)
    td = vonkarman_terms(plate, ns, edges=edges, curvature=k, method="dense")
    tm = vonkarman_terms(plate, ns, edges=edges, curvature=k, method="matrix_free")
    assert isinstance(td, DenseVonKarmanTerms) and isinstance(tm, MatrixFreeVonKarmanTerms)
    assert isinstance(td, VonKarmanTerms) and isinstance(tm, VonKarmanTerms)
    assert td.method == "dense" and tm.method == "matrix_free"
    assert td.cubic_tensor.shape == (ns**2,) * 4 and not hasattr(tm, "cubic_tensor")
    q = _theta(ns, seed=ns).ravel()
    assert _rel(td(q), tm(q)) < 1e-12
    assert _rel(td.cubic(q), tm.cubic(q)) < 1e-12
    if k != (0.0, 0.0):
        assert _rel(td.quadratic(q), tm.quadratic(q)) < 1e-12
    np.testing.assert_allclose(td.potential(q), tm.potential(q), rtol=1e-12)


@pytest.mark.parametrize(
    "method, edges",
    [("dense", "movable"), ("matrix_free", "movable"), ("matrix_free", "immovable")],
)
def test_plate_invariants(method, edges):
    ns = 3
    terms = vonkarman_terms(PLATE, ns, edges=edges, method=method)
    q = _theta(ns, seed=4).ravel()
    R = terms(q)
    J = terms.jacobian(q)
    assert np.max(np.abs(J - J.T)) < 1e-13 * np.max(np.abs(J))
    assert _rel(terms(2 * q), 8 * R) < 1e-14
    assert _rel(jax.grad(terms.potential)(q), R) < 1e-13
    np.testing.assert_allclose(terms.potential(q), q @ R / 4, rtol=1e-13)  # Euler
    np.testing.assert_array_equal(terms.linear, 0.0)
    np.testing.assert_array_equal(terms.quadratic(q), 0.0)
    for seed in range(20):
        assert terms.potential(_theta(ns, seed=100 + seed).ravel()) > 0


@pytest.mark.parametrize("modes, edges, curvature", [
    ((4, 3), "movable", (0.0, 0.0)), ((2, 5), "immovable", (0.0, 0.0)),
    ((3, 3), "movable", (1.5, -0.7)),
])
def test_matrix_free_jacobian_is_the_force_derivative(modes, edges, curvature):
    """The matrix-free Jacobian (formed from the source's sparse quadratic forms, not
    by autodiff) against central differences of the grid force and the dense terms'."""
    terms = vonkarman_terms(PLATE, modes, edges=edges, curvature=curvature,
                            method="matrix_free")
    q = np.random.default_rng(7).normal(size=modes[0] * modes[1]) * 1e-2
    jac = np.asarray(terms.jacobian(q))
    step = 1e-6
    fd = np.stack([(np.asarray(terms(q + step * e)) - np.asarray(terms(q - step * e)))
                   / (2 * step) for e in np.eye(q.size)], axis=1)
    assert _rel(jac, fd) < 1e-7
    dense = vonkarman_terms(PLATE, modes, edges=edges, curvature=curvature, method="dense")
    assert _rel(jac, dense.jacobian(q)) < 1e-12


@pytest.mark.parametrize("method", METHODS)
def test_shell_invariants(method):
    ns, k = 3, (1.5, -0.7)
    terms = vonkarman_terms(PLATE, ns, curvature=k, method=method)
    q = _theta(ns, seed=5).ravel()
    R = terms(q)
    J = terms.jacobian(q)
    assert np.max(np.abs(J - J.T)) < 1e-13 * np.max(np.abs(J))
    assert _rel(jax.grad(terms.potential)(q), R) < 1e-13
    lin, quad, cub = terms.linear @ q, terms.quadratic(q), terms.cubic(q)
    assert _rel(lin + quad + cub, R) < 1e-14
    assert _rel(terms.quadratic(2 * q), 4 * quad) < 1e-14
    assert np.max(np.abs(quad)) > 1e-3 * np.max(np.abs(R))  # not vanishing
    plate_cubic = vonkarman_terms(PLATE, ns, method=method).cubic(q)
    assert _rel(cub, plate_cubic) < 1e-14
    # The unchecked nonlinear part (the reduced model's force) and its potential.
    nl = terms.nonlinear_force(q)
    assert _rel(nl, quad + cub) < 1e-14
    grad_nl = jax.grad(lambda x: terms.nonlinear_potential(x.reshape(ns, ns)))(q)
    assert _rel(grad_nl, nl) < 1e-13


def test_zero_curvature_shell_path_is_the_plate():
    ns = 3
    q = _theta(ns, seed=6)
    plate_r = vonkarman_force(PLATE, q)

    @jax.jit
    def shell(k):  # traced curvature: the shell code path runs with k = 0
        return vonkarman_force(PLATE, q, curvature=(k[0], k[1]))

    # jit and eager round differently, so round-off, not bitwise
    assert _rel(shell(jnp.zeros(2)), plate_r) < 1e-14
    assert _rel(shell(jnp.array([0.5, 0.0])), plate_r) > 1e-3


# --------------------------------------------------------------------------
# Differentiability, jit, errors


@pytest.mark.parametrize(
    "field, edges, k",
    [("h", "immovable", (0.0, 0.0)), ("h", "movable", (0.9, 0.4)), ("a", "movable", (0.9, 0.4))],
)
def test_grad_plate_field_against_finite_differences(field, edges, k):
    ns = 3
    theta = _theta(ns, seed=7)
    weights = np.random.default_rng(8).normal(size=(ns, ns))

    def f(x):
        plate = Plate(**{**{"a": 0.7, "b": 0.4, "h": 0.01}, field: x})
        return jnp.sum(weights * vonkarman_force(plate, theta, edges=edges, curvature=k))

    x0 = float(getattr(PLATE, field))
    g = jax.jit(jax.grad(f))(x0)
    eps = 1e-5 * x0
    fd = (f(x0 + eps) - f(x0 - eps)) / (2 * eps)
    np.testing.assert_allclose(g, fd, rtol=1e-7)


def test_jit_and_flat_input():
    ns = 4
    theta = _theta(ns, seed=9)
    eager = vonkarman_force(PLATE, theta)
    jitted = jax.jit(lambda t: vonkarman_force(PLATE, t))(theta)
    assert _rel(jitted, eager) < 1e-14
    flat = vonkarman_force(PLATE, theta.ravel())
    assert flat.shape == (ns * ns,)
    assert _rel(flat.reshape(ns, ns), eager) < 1e-14
    terms = vonkarman_terms(PLATE, ns, method="auto")
    out = jax.jit(lambda t, q: t(q))(terms, theta.ravel())
    assert _rel(out, flat) < 1e-12


def test_errors_name_the_argument():
    theta = np.zeros((2, 2))
    with pytest.raises(ValueError, match="`edges`"):
        vonkarman_force(PLATE, theta, edges="clamped")
    with pytest.raises(ValueError, match="`theta`"):  # (2, 3) is a rectangular set
        vonkarman_force(PLATE, np.zeros((2, 3, 1)))
    with pytest.raises(ValueError, match="`theta`"):
        vonkarman_force(PLATE, np.zeros(5))
    with pytest.raises(ValueError, match="`modes`"):
        vonkarman_terms(PLATE, 0)
    with pytest.raises(ValueError, match="`curvature`"):
        vonkarman_force(PLATE, theta, curvature=(np.nan, 0.0))
    with pytest.raises(ValueError, match="`curvature`"):
        vonkarman_force(PLATE, theta, curvature=(1.0,))
    with pytest.raises(ValueError, match="`method`"):
        vonkarman_terms(PLATE, 2, method="fft")
    with pytest.raises(ValueError, match="`edges='immovable'`"):
        vonkarman_terms(PLATE, 2, edges="immovable", curvature=(0.1, 0.0))
    terms = vonkarman_terms(PLATE, 2)
    with pytest.raises(ValueError, match="`q`"):
        terms(np.zeros(9))
