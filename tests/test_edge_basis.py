"""The edge-singular circulation basis `sqrt(1 - s^2) U_n(s)` (DESIGN.md section 8).

Checked against an independent spectral-domain computation of the kernel
(Bessel-function transforms, symbol `-|k|/2`), brute-force quadrature of `P` and
`B`, DNV-RP-C205's added mass of a square plate, the sine basis's extrapolated
divergence speed, and finite differences of gradients.
"""

import math
import warnings

import jax
import numpy as np
import pytest
from scipy.integrate import IntegrationWarning
from scipy.integrate import quad as _scipy_quad
from scipy.special import eval_chebyu, jv

import jaxplate as jp
from jaxplate._physics.circulation.edge import (
    EdgeBasis,
    _unit_matrix,
    edge_hypersingular_matrix,
    unit_correlations,
    unit_grid,
)

NU = math.sqrt(2.0 / math.pi)  # the modes' normalisation


def quad(*args, **kwargs):
    """scipy's adaptive quadrature; its round-off notice (it asks for 1e-13 and gets
    1e-14) is not an error here: the comparisons carry their own tolerances."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IntegrationWarning)
        return _scipy_quad(*args, **kwargs)


def _phi(n, x, length=1.0):
    """Mode `n` on `[0, L]`, straight from the definition."""
    s = 2.0 * x / length - 1.0
    return NU * np.sqrt(np.maximum(1.0 - s * s, 0.0)) * eval_chebyu(n, s)


# --- the kernel -----------------------------------------------------------------


@pytest.mark.parametrize("a, b, n1", [(0.5, 0.5, 6), (1.0, 0.3, 5), (0.2, 0.9, 4)])
def test_symmetric_negative_definite_well_conditioned(a, b, n1):
    A = np.asarray(edge_hypersingular_matrix(a, b, n1))
    assert A.shape == (n1 * n1, n1 * n1)
    np.testing.assert_allclose(A, A.T, rtol=0, atol=1e-15 * np.abs(A).max())
    ev = np.linalg.eigvalsh(A)
    assert ev.max() < 0
    # L2-normalised modes (Gram (L/2) delta, as the sine modes): the symbol -|k|/2
    # spreads the spectrum like the largest wavenumber only, ~ n1.
    assert ev.min() / ev.max() < 1.5 * n1


def test_condition_number_grows_about_linearly():
    ns = [3, 6, 12]
    conds = []
    for n in ns:
        ev = np.linalg.eigvalsh(np.asarray(edge_hypersingular_matrix(1.0, 1.0, n)))
        conds.append(ev.min() / ev.max())
    slope = np.polyfit(np.log(ns), np.log(conds), 1)[0]
    assert 0.6 < slope < 1.2


def test_exact_size_scaling_and_axis_swap():
    A1 = np.asarray(edge_hypersingular_matrix(0.6, 0.9, 4))
    A2 = np.asarray(edge_hypersingular_matrix(0.6 * 3.7, 0.9 * 3.7, 4))
    np.testing.assert_allclose(A2, 3.7 * A1, rtol=1e-13, atol=1e-15)
    # A(a, b) with modes (i, j) equals A(b, a) with modes (j, i): a check of the
    # mode layout (index i * n1 + j, the transposition of the pair tables) and of
    # the kernel at aspect ratios 0.45 and 1/0.45 (different (u, v) nodes).
    n = 4
    A = np.asarray(edge_hypersingular_matrix(1.0, 0.45, n)).reshape(n, n, n, n)
    B = np.asarray(edge_hypersingular_matrix(0.45, 1.0, n)).reshape(n, n, n, n)
    np.testing.assert_allclose(A, B.transpose(1, 0, 3, 2), rtol=0, atol=1e-13 * np.abs(A).max())


def test_parity_decoupling():
    n = 5
    A = np.asarray(edge_hypersingular_matrix(1.0, 0.7, n)).reshape(n, n, n, n)
    i, j, k, m = np.meshgrid(*(np.arange(n),) * 4, indexing="ij")
    opposite = ((i + k) % 2 == 1) | ((j + m) % 2 == 1)
    assert np.all(A[opposite] == 0.0)
    assert np.all(A[~opposite] != 0.0)


def test_correlations_against_brute_force():
    # The 1-D correlation tables, against adaptive quadrature of the definitions
    # (scipy's algebraic-weight rule for the derivative's endpoint square roots),
    # at lags away from the nearly singular u -> 0 that only the graded rule reaches.
    n1 = 4
    u = np.array([1e-3, 0.05, 0.4, 0.9, 0.999])
    s, c = unit_correlations(n1, u)
    k = 0
    for p in range(n1):
        for q in range(p, n1, 2):
            for j, uj in enumerate(u):
                sv = quad(lambda x: _phi(p, x) * _phi(q, x - uj), uj, 1.0,
                          epsabs=1e-15, epsrel=1e-13, limit=200)[0]

                def dphi_times_root(n, x):
                    # phi_n'(x) sqrt(x (1 - x)) = -NU (n + 1) T_(n+1)(2x - 1)
                    return -NU * (n + 1) * np.cos((n + 1) * np.arccos(np.clip(2 * x - 1, -1, 1)))

                cv = quad(lambda x: dphi_times_root(p, x) * dphi_times_root(q, x - uj)
                          / np.sqrt(x * (1.0 + uj - x)), uj, 1.0, weight="alg",
                          wvar=(-0.5, -0.5), epsabs=1e-15, epsrel=1e-13, limit=200)[0]
                assert abs(s[k, j] - sv) < 1e-13, (p, q, uj)
                assert abs(c[k, j] - cv) < 1e-11 * max(1.0, abs(cv)), (p, q, uj)
            k += 1


def test_kernel_quadrature_at_round_off():
    # The graded (u, v) rule against a much finer one (ratio 0.15, 40 points a panel).
    for beta in (1.0, 0.08, 6.0):
        ref = np.asarray(_unit_matrix(beta, 6, 40, 0.15))
        errs = [np.abs(np.asarray(_unit_matrix(beta, 6, q)) - ref).max() / np.abs(ref).max()
                for q in (8, 12, 16)]
        assert errs[0] > errs[1] > 1e-13 and errs[2] < 1e-13, (beta, errs)
    u, w = unit_grid(6)
    assert np.all(np.diff(u) > 0) and abs(w.sum() - 1.0) < 1e-14


def _spectral_unit(n1, beta, big_k):
    """`A` of `[0, 1] x [0, beta]` by the spectral route (independent of the library).

    `A[p, q] = -(1/2) (2 pi)^-2 int |k| conj(chi_p^) chi_q^ dk`, with
    `int_-1^1 sqrt(1 - s^2) U_n(s) e^{-i k s} ds = pi (n+1) (-i)^n J_(n+1)(k) / k`.
    With `alpha = kx / 2`, `eta = beta ky / 2` this is
    `-(4 beta / pi^2) Cx Cy int_0^inf int_0^inf sqrt(alpha^2 + eta^2 / beta^2)
    e_x(alpha) e_y(eta)`, `e_pq = J_(p+1) J_(q+1) / alpha^2`,
    `C_pq = (pi/2)(p+1)(q+1)(-1)^((p-q)/2)`. The box `[0, K]^2` by Gauss-Legendre
    (panels of length pi, graded at the cone point 0); beyond `K` the Hankel
    asymptotics `e ~ (sigma + cos(2 alpha - (p+q+3) pi/2)) / (pi alpha^3)`, the
    non-oscillatory part integrated in closed form, the oscillatory part by one
    integration by parts. The remaining error is O(K^-3).
    """
    gam = 1.0 / beta
    big_k = math.pi * round(big_k / math.pi)
    x, w = np.polynomial.legendre.leggauss(16)
    x, w = 0.5 * (x + 1), 0.5 * w
    edges = np.concatenate([[0.0], math.pi * 0.25 ** np.arange(8, 0, -1.0),
                            np.arange(math.pi, big_k + 1e-9, math.pi)])
    al = (edges[:-1, None] + np.diff(edges)[:, None] * x).ravel()
    wa = (np.diff(edges)[:, None] * w).ravel()
    n = np.arange(n1)
    j = np.array([jv(m + 1, al) for m in n])
    e = j[:, None, :] * j[None, :, :] / al**2
    dn = n[:, None] - n[None, :]
    sig = np.where(dn % 2 == 0, (-1.0) ** (dn // 2), 0.0)
    phi = (n[:, None] + n[None, :] + 3) * np.pi / 2
    ew = (e * wa).reshape(n1 * n1, -1)
    box = ew @ np.sqrt(al[:, None] ** 2 + (gam * al[None, :]) ** 2) @ ew.T

    def far(c):
        # int_K^inf sqrt(alpha^2 + c^2) / alpha^3 d alpha, closed form.
        c = np.maximum(c, 1e-300)
        return np.sqrt(big_k**2 + c**2) / (2 * big_k**2) + np.arcsinh(c / big_k) / (2 * c)

    def tail(c):
        non = sig[:, :, None] * far(c)[None, None, :] / np.pi
        osc = -(np.sqrt(big_k**2 + c**2) / big_k**3)[None, None, :] * np.sin(
            2 * big_k - phi)[:, :, None] / (2 * np.pi)
        return (non + osc).reshape(n1 * n1, -1)

    corner = quad(lambda t: far(np.array([gam * t]))[0] / (np.pi * t**3), big_k, np.inf,
                  epsabs=0, epsrel=1e-12)[0] / np.pi
    total = box + tail(gam * al) @ ew.T + ew @ (gam * tail(al / gam)).T
    total = (total + corner * np.outer(sig.ravel(), sig.ravel())).reshape((n1,) * 4)
    cc = (np.pi / 2) * (n[:, None] + 1) * (n[None, :] + 1) * sig
    A = -(4 * beta / np.pi**2) * cc[:, :, None, None] * cc[None, None, :, :] * total
    return A.transpose(0, 2, 1, 3).reshape(n1 * n1, n1 * n1)


@pytest.mark.parametrize("beta", [0.6, 1.7])
def test_kernel_agrees_with_spectral_route(beta):
    n1 = 4
    A = np.asarray(edge_hypersingular_matrix(1.0, beta, n1))
    s1, s2 = _spectral_unit(n1, beta, 300.0), _spectral_unit(n1, beta, 600.0)
    scale = np.abs(A).max()
    # The spectral route's own truncation error falls like K^-3 ...
    e1, e2 = np.abs(s1 - A).max() / scale, np.abs(s2 - A).max() / scale
    assert 5 < e1 / e2 < 12 and e2 < 1e-7
    # ... and its Richardson extrapolation agrees with the library to 1e-9.
    extrapolated = (8 * s2 - s1) / 7
    np.testing.assert_allclose(extrapolated, A, rtol=0, atol=2e-9 * scale)


# --- P and B ----------------------------------------------------------------------


@pytest.mark.parametrize("plate_modes", [3, (3, 2)])
def test_inner_products_against_quadrature(plate_modes):
    a, b, n1 = 0.7, 0.3, 4
    nx, ny = (plate_modes, plate_modes) if isinstance(plate_modes, int) else plate_modes
    _, P, B = EdgeBasis().galerkin_matrices(a, b, n1, plate_modes)
    assert P.shape == B.shape == (n1 * n1, nx * ny)

    def brute(n, i, length, derivative):
        f = (lambda x: i * np.pi / length * np.cos(i * np.pi * x / length)) if derivative \
            else (lambda x: np.sin(i * np.pi * x / length))
        # phi_n = NU sqrt(x (L - x)) (2/L) U_n: the algebraic weight takes the root.
        g = lambda x: NU * (2 / length) * eval_chebyu(n, 2 * x / length - 1) * f(x)  # noqa: E731
        return quad(g, 0.0, length, weight="alg", wvar=(0.5, 0.5), epsabs=1e-15,
                    epsrel=1e-14, limit=200)[0]

    px = np.array([[brute(n, i, a, False) for i in range(1, nx + 1)] for n in range(n1)])
    bx = np.array([[brute(n, i, a, True) for i in range(1, nx + 1)] for n in range(n1)])
    py = np.array([[brute(n, j, b, False) for j in range(1, ny + 1)] for n in range(n1)])
    np.testing.assert_allclose(np.asarray(P), np.kron(px, py), rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(B), np.kron(bx, py), rtol=0, atol=1e-13)
    # Closed form from the Fourier transform pi (n+1) (-i)^n J_(n+1)(k) / k
    # (DESIGN.md section 8): on [0, 1], sin(i pi x) = Im e^{i i pi/2} e^{i (i pi/2) s}.
    n, i = np.meshgrid(np.arange(n1), np.arange(1, nx + 1), indexing="ij")
    k = i * np.pi / 2
    ft = (NU / 2) * np.pi * (n + 1) * jv(n + 1, k) / k * 1j ** ((i + n) % 4)
    np.testing.assert_allclose(px, a * ft.imag, rtol=0, atol=1e-14)
    np.testing.assert_allclose(bx, 2 * k * ft.real, rtol=0, atol=1e-13)


def test_plate_mode_grids_are_consistent():
    basis = EdgeBasis()
    _, P44, B44 = basis.galerkin_matrices(0.5, 0.4, 3, 4)
    _, Pt, Bt = basis.galerkin_matrices(0.5, 0.4, 3, (4, 4))
    np.testing.assert_array_equal(P44, Pt)
    np.testing.assert_array_equal(B44, Bt)
    # (quadrature sizes follow the mode counts: equal to round-off, not bitwise)
    # (nx, ny) = (4, 2) picks the plate modes (i, j <= 2) out of the 4 x 4 grid.
    _, P42, B42 = basis.galerkin_matrices(0.5, 0.4, 3, (4, 2))
    keep = [(i - 1) * 4 + (j - 1) for i in range(1, 5) for j in range(1, 3)]
    np.testing.assert_allclose(P42, np.asarray(P44)[:, keep], rtol=0, atol=1e-15)
    np.testing.assert_allclose(B42, np.asarray(B44)[:, keep], rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="plate_modes"):
        basis.galerkin_matrices(0.5, 0.4, 3, (4, 2, 1))
    with pytest.raises(ValueError, match="`order`"):
        edge_hypersingular_matrix(0.5, 0.4, 3, order=4)
    with pytest.raises(ValueError, match="aspect ratio"):
        edge_hypersingular_matrix(1.0, 1e-4, 3)


# --- physics ----------------------------------------------------------------------


def _rigid_added_mass_coefficient(n1, a=1.0, b=1.0):
    """`C_A = m_a / (rho (pi/4) a^2 b)`, `m_a = -rho p^T A^-1 p`, `p_n = int chi_n`."""
    A = np.asarray(edge_hypersingular_matrix(a, b, n1))
    # int chi_n over the plate, by quadrature (only n = (0, 0) is nonzero).
    ints = np.array([quad(lambda x: _phi(n, x), 0, 1, epsabs=1e-15)[0] for n in range(n1)])
    p = np.outer(a * ints, b * ints).reshape(-1)
    return -p @ np.linalg.solve(A, p) / (np.pi / 4 * a * a * b)


def test_rigid_plate_added_mass_dnv():
    # DNV-RP-C205, square plate: C_A = 0.579. The sine basis needs extrapolation
    # from N1 ~ 20 to reach 1 % (tests/test_fluid.py); here measured:
    # N1 = 1: 0.57638, 3: 0.578932, 5: 0.5789999, 8: 0.5790081, 12: 0.5790102,
    # 16: 0.5790105.
    ns = [1, 2, 3, 4, 5, 8, 12, 16]
    ca = np.array([_rigid_added_mass_coefficient(n) for n in ns])
    # Variational: nested spaces, the added mass can only grow.
    assert np.all(np.diff(ca) >= -1e-14)
    assert abs(ca[0] - 0.579) / 0.579 > 1e-3  # one mode is not enough ...
    assert np.all(np.abs(ca[2:] - 0.579) / 0.579 < 1e-3)  # ... from N1 = 3 it is
    # Converged to 1e-6: DNV's three digits hold.
    assert abs(ca[-1] - ca[-2]) < 1e-6 * ca[-1]
    assert abs(round(ca[-1], 3) - 0.579) < 1e-12
    # Size scaling rho a^3.
    np.testing.assert_allclose(_rigid_added_mass_coefficient(3, 0.3, 0.3), ca[2], rtol=1e-12)


def _divergence(n1, basis, ns=4):
    with warnings.catch_warnings():
        # linear_model's N1 >= Ns + 2 advice is the sine basis's; measured here.
        warnings.filterwarnings("ignore", message="`circulation_modes`")
        fluid = jp.PotentialFlow(circulation_modes=n1, basis=basis)
        return float(jp.linear_model(jp.Plate(), fluid, ns).divergence_speeds()[0])


def test_divergence_converges_spectrally_and_agrees_with_sine_basis():
    # Seed plate (steel 0.5 x 0.5 x 0.02 m, water), Ns = 4.
    ref = _divergence(16, EdgeBasis())
    ns = np.array([2, 4, 6, 8])
    err = np.array([abs(_divergence(int(n), EdgeBasis()) - ref) / ref for n in ns])
    # Local algebraic orders -dlog(err)/dlog(N1) grow (faster than any power):
    # measured 6.3, 10.1, 15.1 (errors 3e-2, 4e-4, 6e-6, 8e-8).
    orders = -np.diff(np.log(err)) / np.diff(np.log(ns))
    assert np.all(np.diff(orders) > 2) and orders[0] > 4, orders
    assert err[-1] < 1e-6
    # The sine basis converges like 1/N1 (local order ~1) ...
    sine_n = np.array([12, 16, 24])
    sine = np.array([_divergence(int(n), jp.SineBasis()) for n in sine_n])
    sine_orders = -np.diff(np.log(sine - ref)) / np.diff(np.log(sine_n))
    assert np.all((sine_orders > 0.7) & (sine_orders < 1.5)), sine_orders
    # ... the edge basis at N1 = 4 beats it at N1 = 24 ...
    assert err[1] < 0.1 * (sine[-1] - ref) / ref
    # ... and its extrapolation (quadratic in 1/N1) agrees with the edge basis within
    # its own error estimate (the gap to the linear extrapolation of the last two).
    h = 1.0 / sine_n
    quadratic = np.polyval(np.polyfit(h, sine, 2), 0.0)
    linear = np.polyval(np.polyfit(h[-2:], sine[-2:], 1), 0.0)
    assert abs(quadratic - ref) < abs(quadratic - linear)


def test_gradient_in_plate_sides_against_finite_differences():
    water = jp.PotentialFlow(circulation_modes=6, basis=EdgeBasis())

    def vd(a, b):
        return jp.linear_model(jp.Plate(a=a, b=b), water, 3).divergence_speeds()[0]

    grad = jax.jit(jax.grad(vd, argnums=(0, 1)))(0.5, 0.4)
    f = jax.jit(vd)
    for k, x in enumerate((0.5, 0.4)):
        h = 1e-5 * x
        up = [0.5, 0.4]
        down = [0.5, 0.4]
        up[k] += h
        down[k] -= h
        fd = (float(f(*up)) - float(f(*down))) / (2 * h)
        assert abs(float(grad[k]) - fd) < 1e-6 * abs(fd), (k, float(grad[k]), fd)
    # The kernel alone, in the aspect ratio (traced path).
    g = float(jax.grad(lambda beta: edge_hypersingular_matrix(1.0, beta, 4).sum())(0.7))
    h = 1e-5
    fd = float(edge_hypersingular_matrix(1.0, 0.7 + h, 4).sum()
               - edge_hypersingular_matrix(1.0, 0.7 - h, 4).sum()) / (2 * h)
    assert abs(g - fd) < 1e-7 * abs(fd)
