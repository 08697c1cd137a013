"""Independent reference values of the hypersingular Galerkin matrix.

Shares no code with jaxplate. Two routes to one entry

    A[(i,j),(l,m)] = (1/4pi) f.p. int_S int_S psi_ij(x) psi_lm(xi) / |x - xi|^3

on `S = [0,a] x [0,b]`, `psi_ij = sin(i pi x/a) sin(j pi y/b)`:

(a) real space, `weak_form_entry_scipy`: the weak (Maue/Nedelec) form

        A = -(1/4pi) int_S int_S grad psi_ij(x) . grad psi_lm(xi) / |x - xi|,

    reduced to 2-D with the 1-D correlations `c[f,g](u) = int f(x) g(x-u) dx`
    (closed form below) and integrated with `scipy.integrate.dblquad` in polar
    coordinates about the origin on the eight triangles (four quadrants, each
    cut at its diagonal), where the Jacobian `r` cancels the `1/r`.

(b) Fourier space, `fourier_entry`: with `f^(k) = int f(x) exp(-i k.x) dx`,
    Parseval and the 2-D transform `(1/|x|)^ = 2 pi / |k|` give

        A = -(1/4pi) (2pi)^-2 int (2pi/|k|) |k|^2 conj(psi_ij^) psi_lm^ dk
          = -1/(2 (2pi)^2) int |k| conj(psi_ij^) psi_lm^ dk,

    i.e. the symbol `-|k|/2`. The 2-D integral is evaluated by subtracting the
    separable part `|kx| + |ky|` (done as products of 1-D integrals), so the
    remainder decays like `|k|^-4` instead of `|k|^-3`; its tail beyond the
    cut-off is added from its leading asymptote.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import scipy.integrate as si

__all__ = [
    "sine_correlation",
    "derivative_correlation",
    "correlation_by_quad",
    "weak_form_entry_scipy",
    "sine_transform_1d",
    "fourier_entry",
    "fourier_parseval_1d",
]


# ---------------------------------------------------------------------------
# 1-D correlations of sin(i pi x / L) and its derivative on [0, L].
#
# c[f,g](u) = int_{max(0,u)}^{min(L,L+u)} f(x) g(x-u) dx,   |u| <= L.
# With al = i pi/L, be = l pi/L and sin A sin B = (cos(A-B) - cos(A+B))/2,
#   A - B = (al - be) x + be u,   A + B = (al + be) x - be u:
#   s(u) = c[sin al x, sin be x](u)
#        = 1/2 [J(al - be, be u) - J(al + be, -be u)]
#   c(u) = c[al cos al x, be cos be x](u)
#        = al be / 2 [J(al - be, be u) + J(al + be, -be u)]
# with J(k, phi) = int_{x0}^{x1} cos(k x + phi) dx
#               = (sin(k x1 + phi) - sin(k x0 + phi)) / k      (k != 0)
#               = (x1 - x0) cos(phi)                           (k == 0, i == l).
# ---------------------------------------------------------------------------


def _J(kappa_is_zero: bool, kappa: float, phi: float, x0: float, x1: float) -> float:
    if kappa_is_zero:
        return (x1 - x0) * math.cos(phi)
    return (math.sin(kappa * x1 + phi) - math.sin(kappa * x0 + phi)) / kappa


def _pieces(L: float, i: int, l: int, u: float):
    x0 = max(0.0, u)
    x1 = min(L, L + u)
    al = i * math.pi / L
    be = l * math.pi / L
    jm = _J(i == l, al - be, be * u, x0, x1)
    jp = _J(False, al + be, -be * u, x0, x1)
    return al, be, jm, jp


def sine_correlation(L: float, i: int, l: int, u: float) -> float:
    """`int sin(i pi x/L) sin(l pi (x-u)/L) dx` over the overlap, closed form."""
    _, _, jm, jp = _pieces(L, i, l, u)
    return 0.5 * (jm - jp)


def derivative_correlation(L: float, i: int, l: int, u: float) -> float:
    """Correlation of the derivatives `(i pi/L) cos(i pi x/L)`, closed form."""
    al, be, jm, jp = _pieces(L, i, l, u)
    return 0.5 * al * be * (jm + jp)


def correlation_by_quad(L: float, i: int, l: int, u: float, derivative: bool):
    """The same correlations from their definition with `scipy.integrate.quad`
    (a check of the closed forms, not used by the references)."""
    al = i * math.pi / L
    be = l * math.pi / L
    if derivative:

        def f(x):
            return al * math.cos(al * x) * be * math.cos(be * (x - u))
    else:

        def f(x):
            return math.sin(al * x) * math.sin(be * (x - u))

    scale = al * be if derivative else 1.0
    val, _ = si.quad(f, max(0.0, u), min(L, L + u), epsabs=1e-13 * scale * L,
                     epsrel=1e-12, limit=200)
    return val


# ---------------------------------------------------------------------------
# (a) Weak form in real space, scipy dblquad.
# ---------------------------------------------------------------------------


def weak_form_entry_scipy(
    a: float,
    b: float,
    i: int,
    j: int,
    l: int,
    m: int,
    epsabs: float = 1e-13,
    epsrel: float = 1e-11,
    full_output: bool = False,
):
    """`A[(i,j),(l,m)]` from the weak form, reduced to 2-D, by `dblquad`.

    `A = -(1/4pi) int_{-a}^{a} int_{-b}^{b} (cx(u) sy(v) + sx(u) cy(v)) / r`,
    `cx = c[d_i, d_l]`, `sx = c[s_i, s_l]` on `[0,a]`, `cy, sy` likewise with
    `(j, m)` on `[0,b]`. Each quadrant `(su u, sv v)`, `u, v >= 0`, is split at
    its diagonal into two triangles; in polar coordinates `(r, t)` the
    integrand `r F / r = F` is smooth there (the correlations are analytic on
    `u > 0` and on `u < 0`).

    **Returns:** `(value, error_estimate)`; the estimate is the sum of the
    eight `dblquad` estimates times `1/4pi`. `IntegrationWarning`s are
    caught (they occur for entries that vanish by parity, where the pieces
    cancel); with `full_output=True` the return is
    `(value, error_estimate, warning_messages)`.
    """
    a = float(a)
    b = float(b)
    t_diag = math.atan2(b, a)

    def F(u, v):
        return (
            derivative_correlation(a, i, l, u) * sine_correlation(b, j, m, v)
            + sine_correlation(a, i, l, u) * derivative_correlation(b, j, m, v)
        )

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", si.IntegrationWarning)
        total, err = _eight_triangles(F, a, b, t_diag, epsabs, epsrel)
    messages = [str(w.message) for w in caught
                if issubclass(w.category, si.IntegrationWarning)]
    c = -1.0 / (4.0 * math.pi)
    if full_output:
        return c * total, abs(c) * err, messages
    return c * total, abs(c) * err


def _eight_triangles(F, a, b, t_diag, epsabs, epsrel):
    total = 0.0
    err = 0.0
    for su in (1.0, -1.0):
        for sv in (1.0, -1.0):

            def g(r, t, su=su, sv=sv):
                return F(su * r * math.cos(t), sv * r * math.sin(t))

            # Triangle with the u-edge: 0 <= t <= t_diag, r <= a / cos t.
            v1, e1 = si.dblquad(
                g, 0.0, t_diag, 0.0, lambda t: a / math.cos(t),
                epsabs=epsabs, epsrel=epsrel,
            )
            # Triangle with the v-edge: t_diag <= t <= pi/2, r <= b / sin t.
            v2, e2 = si.dblquad(
                g, t_diag, 0.5 * math.pi, 0.0, lambda t: b / math.sin(t),
                epsabs=epsabs, epsrel=epsrel,
            )
            total += v1 + v2
            err += e1 + e2
    return total, err


# ---------------------------------------------------------------------------
# (b) Fourier route.
#
# 1-D transform of sin(al x) on [0, L], al = i pi/L:
#   S_i(k) = int_0^L sin(al x) e^{-ikx} dx
#          = (1/2i) [B(k - al) - B(k + al)],
#   B(q)   = int_0^L e^{-iqx} dx = L e^{-iqL/2} sinc(qL/2),  sinc z = sin z / z,
# which equals al (1 - (-1)^i e^{-ikL}) / (al^2 - k^2) away from k = +-al and is
# evaluated through the sincs so the removable singularities are harmless.
# For the tails (k > al, be) the exact rational form gives
#   Re conj(S_i) S_l = al be [1 + e_i e_l - (e_i + e_l) cos kL]
#                      / ((k^2 - al^2)(k^2 - be^2)),     e_i = (-1)^i,
# and conj(S_i(-k)) S_l(-k) = conj(conj(S_i(k)) S_l(k)) (real functions).
# ---------------------------------------------------------------------------


def sine_transform_1d(L: float, i: int, k):
    """`int_0^L sin(i pi x/L) exp(-i k x) dx` for an array `k` (complex)."""
    k = np.asarray(k, dtype=float)
    al = i * np.pi / L

    def B(q):
        return L * np.exp(-0.5j * q * L) * np.sinc(0.5 * q * L / np.pi)

    return (B(k - al) - B(k + al)) / 2j


def _gauss_panels(edges, n):
    """Composite Gauss-Legendre nodes and weights on consecutive `edges`."""
    x, w = np.polynomial.legendre.leggauss(n)
    edges = np.asarray(edges, dtype=float)
    lo = edges[:-1, None]
    hi = edges[1:, None]
    nodes = 0.5 * (hi - lo) * x[None, :] + 0.5 * (hi + lo)
    weights = 0.5 * (hi - lo) * w[None, :]
    return nodes.ravel(), weights.ravel()


def _tail_1d(L, i, l, K, power):
    """`2 int_K^inf k^power Re conj(S_i(k)) S_l(k) dk` (so: both signs of k),
    from the exact rational form, with QAWF for the oscillating part."""
    al = i * math.pi / L
    be = l * math.pi / L
    ei = (-1) ** i
    el = (-1) ** l

    def rat(k):
        return k**power * al * be / ((k * k - al * al) * (k * k - be * be))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", si.IntegrationWarning)
        smooth = 0.0
        if 1 + ei * el != 0:
            smooth, _ = si.quad(rat, K, np.inf, epsabs=1e-15, epsrel=1e-12,
                                limit=200)
            smooth *= 1 + ei * el
        osc = 0.0
        if ei + el != 0:
            osc, _ = si.quad(rat, K, np.inf, weight="cos", wvar=L, epsabs=1e-15,
                             limit=200)
            osc *= -(ei + el)
    return 2.0 * (smooth + osc)


def _line_integrals(L, i, l, K, panel, n):
    """`X0 = int F dk` and `X1 = int |k| F dk` over the real line,
    `F = conj(S_i) S_l`: Gauss panels on [0, K] plus the exact-form tail."""
    edges = np.arange(0.0, K + 0.5 * panel, panel)
    k, w = _gauss_panels(edges, n)
    F = np.real(np.conj(sine_transform_1d(L, i, k)) * sine_transform_1d(L, l, k))
    K = edges[-1]
    X0 = 2.0 * np.sum(w * F) + _tail_1d(L, i, l, K, 0)
    X1 = 2.0 * np.sum(w * k * F) + _tail_1d(L, i, l, K, 1)
    X2 = 2.0 * np.sum(w * k * k * F) + _tail_1d(L, i, l, K, 2)
    return X0, X1, X2, K


def fourier_parseval_1d(L, i, l, kmax_periods=400.0):
    """`(1/2pi) int conj(S_i) S_l dk`, which Parseval says is `(L/2) delta_il`:
    a check of the transform and of the `2pi` normalisation."""
    X0, _, _, _ = _line_integrals(L, i, l, kmax_periods * 2 * np.pi / L,
                               np.pi / L, 16)
    return X0 / (2 * np.pi)


def fourier_entry(
    a: float,
    b: float,
    i: int,
    j: int,
    l: int,
    m: int,
    kmax_periods: float = 40.0,
    nodes_per_half_period: int = 8,
    return_parts: bool = False,
):
    """`A[(i,j),(l,m)] = -1/(2 (2pi)^2) int_{R^2} |k| conj(psi_ij^) psi_lm^ dk`.

    `psi^(k) = S_i(kx; a) S_j(ky; b)`, so with `Fx = conj(S_i) S_l`,
    `Gy = conj(S_j) S_m`, write `|k| = |kx| + |ky| + R(k)`:

        int |k| Fx Gy dk = X1 Y0 + X0 Y1 + int R Fx Gy dk,

    `X0 = int Fx`, `X1 = int |kx| Fx` (1-D, tails exact) and likewise `Y0, Y1`.
    `R = |k| - |kx| - |ky|` vanishes on the axes, where `Fx Gy` decays slowest,
    so the remainder's radial density falls like `|k|^-4`. It is integrated in
    polar coordinates (four angular quadrants, so `R` is smooth inside each)
    up to `K = kmax_periods * 2pi / min(a,b)`; beyond, the band near the
    `kx` axis contributes `-Y1 int_{|kx|>K} Fx` to leading order (since
    `R ~ -|ky|` there), and likewise for the `ky` axis.

    The tail estimate leaves an error that fell like `K^-4.5` in checks
    against (a): about 1e-7 relative for low modes (`<= 3`) with the
    defaults, 1e-6 with `kmax_periods=20`. Quadrature in `k` uses 8
    Gauss points per half oscillation period; 12 changed nothing.
    """
    a = float(a)
    b = float(b)
    Lmin = min(a, b)
    Lmax = max(a, b)
    K = kmax_periods * 2 * np.pi / Lmin
    panel = np.pi / Lmax  # half the shortest oscillation period in k
    X0, X1, X2, K = _line_integrals(a, i, l, K, panel, nodes_per_half_period)
    Y0, Y1, Y2, _ = _line_integrals(b, j, m, K, panel, nodes_per_half_period)

    # Remainder, polar: int_0^K dk k int dt R(k, t) Fx(k cos t) Gy(k sin t).
    redges = np.arange(0.0, K + 0.5 * panel, panel)
    rem = 0.0
    ng = nodes_per_half_period
    xr, wr = np.polynomial.legendre.leggauss(ng)
    for q in range(len(redges) - 1):
        r0, r1 = redges[q], redges[q + 1]
        rk = 0.5 * (r1 - r0) * xr + 0.5 * (r1 + r0)
        rw = 0.5 * (r1 - r0) * wr
        # Angular resolution: k cos t sweeps [0, r1], i.e. r1 Lmax / pi half
        # periods over the quadrant; Gauss-Legendre clusters at the axes.
        nt = int(max(16, 2 * ng * r1 * Lmax / np.pi / 4 + 16))
        nt = min(nt, 4096)
        t, tw = np.polynomial.legendre.leggauss(nt)
        t = 0.25 * np.pi * (t + 1.0)
        tw = 0.25 * np.pi * tw
        kk = rk[:, None]
        c = np.cos(t)[None, :]
        s = np.sin(t)[None, :]
        Rfac = kk * (1.0 - c - s)  # |k| - |kx| - |ky| in every quadrant
        # Quadrants (-kx, -ky) give the complex conjugate of (kx, ky) (real
        # modes), so two quadrants, doubled, cover the plane.
        kx = kk * c
        Fx = np.conj(sine_transform_1d(a, i, kx)) * sine_transform_1d(a, l, kx)
        for sy in (1.0, -1.0):
            ky = sy * kk * s
            Gy = np.conj(sine_transform_1d(b, j, ky)) * sine_transform_1d(b, m, ky)
            val = np.real(Rfac * Fx * Gy)
            rem += 2.0 * np.sum(rw[:, None] * kk * val * tw[None, :])
    # R = |k| - |kx| - |ky| ~ -|ky| + ky^2 / (2 |kx|) in the band along the
    # kx axis, so the tail there is -Y1 int Fx + (Y2/2) int Fx/|kx| over
    # |kx| > K (and the same with x and y swapped); error O(K^-5 log K).
    tail = (
        -Y1 * _tail_1d(a, i, l, K, 0)
        - X1 * _tail_1d(b, j, m, K, 0)
        + 0.5 * Y2 * _tail_1d(a, i, l, K, -1)
        + 0.5 * X2 * _tail_1d(b, j, m, K, -1)
    )
    total = X1 * Y0 + X0 * Y1 + rem + tail
    value = -total / (2.0 * (2.0 * np.pi) ** 2)
    if return_parts:
        return value, dict(X0=X0, X1=X1, X2=X2, Y0=Y0, Y1=Y1, Y2=Y2, rem=rem, tail=tail, K=K)
    return value
