"""The kernel integrals: Galerkin matrix of the hypersingular operator of the fluid.

    A[p, q] = (1/4 pi) f.p. int_S int_S psi_p(x) psi_q(xi) / |x - xi|^3 dS dS

in the sine basis `psi_(i,j) = sin(i pi x/a) sin(j pi y/b)`, by the exact steps of
DESIGN.md section 2: the weak form `-(1/4 pi) int int grad psi_p . grad psi_q / r`
(Maue 1949; Nedelec 2001, Thm. 3.4.2); the 4-D to 2-D reduction by the 1-D
correlations `c[f, g](u) = int f(x) g(x - u) dx`, whose reflection `c(-u) = (-1)^(p+q)
c(u)` uncouples opposite parities and folds the four quadrants of `(u, v)` onto one;
polar Gauss-Legendre on the quadrant's two triangles (the `1/r` cancels against the
Jacobian: exponential convergence). Every correlation is a fixed combination of `sin(m
pi u/L)` and `(1 - u/L) cos(m pi u/L)` (`_correlation_coefficients`), so the quadrature
is one small Gram matrix.

By `A(s a, s b) = s A(a, b)` only the aspect ratio `b / a` is computed (cached when
concrete), differentiated in forward mode (`_forward`).
"""

import functools
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._custom_types import as_real, to_device
from .._validation import check_count, check_mode_count, check_positive, is_concrete


def default_order(n1: int, n2: int) -> int:
    """Gauss points per direction and panel that reach round-off (1e-13 to 2e-12 of the
    largest entry for `n = 4 ... 32`, aspect ratios 1/30 to 10: benchmarks/results/kernel.md)."""
    return 2 * max(n1, n2) + 12


def check_order(order: int, n1: int, n2: int) -> int:
    """`order` checked against the measured convergence of the rule for `n1 x n2`:
    refused at `max(n1, n2)` points or fewer, a warning below `2 max(n1, n2) + 6`."""
    n = max(n1, n2)
    if order <= n:
        raise ValueError(
            f"`order` = {order} Gauss points is too low for {n1} x {n2} modes: at "
            f"max(n1, n2) = {n} points or fewer the measured error is 0.3 to 9 of the "
            "largest entry and the matrix can lose negative definiteness. Use order >= "
            f"{2 * n + 6} (the default, {default_order(n1, n2)}, is at round-off)."
        )
    if order < 2 * n + 6:
        warnings.warn(
            f"`order` = {order} Gauss points is low for {n1} x {n2} modes: the measured "
            f"error of the rule from {n + 1} to {2 * n + 5} points falls from ~0.5 to "
            f"~1e-6 of the largest entry. Use order >= {2 * n + 6} (error below 6e-9), "
            f"or the default ({default_order(n1, n2)}, at round-off).",
            stacklevel=3,
        )
    return order


def _sine_table(t, n: int):
    """`cos(m pi t)`, `sin(m pi t)` for `m = 1 ... n`, each of shape `(n, Q)` (direct
    evaluation: quicker to compile than a recurrence)."""
    angles = jnp.arange(1, n + 1, dtype=t.dtype)[:, None] * (jnp.pi * t)[None, :]
    return jnp.cos(angles), jnp.sin(angles)


def _correlation_basis(t, n: int):
    """The functions of `t = u / L` that every correlation is a combination of:
    `sin(m pi t)` and `(1 - t) cos(m pi t)`, `m = 1 ... n`, shape `(2 n, Q)`."""
    cos, sin = _sine_table(t, n)
    return jnp.concatenate([sin, (1.0 - t)[None, :] * cos])


def _correlation_coefficients(p, q, n: int):
    """Closed-form correlations as combinations of `_correlation_basis`.

    With `k = n pi / L`, `t = u / L`, `S_m = sin(m pi t)`, `C_m = cos(m pi t)` and
    `p + q` even (the only pairs that couple), the integrals of
    `s[p, q](u) = int_u^L sin(kp x) sin(kq (x - u)) dx` and
    `c[p, q](u) = kp kq int_u^L cos(kp x) cos(kq (x - u)) dx` are, for `p != q`,

        s = (L / 2 pi) [(S_q - S_p) / (p - q) + (S_q + S_p) / (p + q)],
        c = (p q pi / 2 L) [(S_q - S_p) / (p - q) - (S_q + S_p) / (p + q)],

    and for `p = q`, `s = (L / 2) [(1 - t) C_q + S_q / (q pi)]`,
    `c = (q^2 pi^2 / 2 L) [(1 - t) C_q - S_q / (q pi)]`.

    **Returns:** `(ms, mc)`, NumPy arrays of shape `(P, 2 n)` with
    `s = L ms @ basis` and `c = (mc @ basis) / L`.
    """
    ms = np.zeros((len(p), 2 * n))
    mc = np.zeros((len(p), 2 * n))
    for k, (i, j) in enumerate(zip(p.tolist(), q.tolist())):
        if i == j:
            ms[k, n + j - 1] = 0.5
            ms[k, j - 1] = 0.5 / (j * np.pi)
            mc[k, n + j - 1] = 0.5 * (j * np.pi) ** 2
            mc[k, j - 1] = -0.5 * j * np.pi
        else:
            dif, tot = 1.0 / (i - j), 1.0 / (i + j)
            ms[k, j - 1] = (dif + tot) / (2 * np.pi)
            ms[k, i - 1] = (tot - dif) / (2 * np.pi)
            mc[k, j - 1] = 0.5 * i * j * np.pi * (dif - tot)
            mc[k, i - 1] = -0.5 * i * j * np.pi * (dif + tot)
    return ms, mc


def panel_counts(beta: float) -> tuple[int, int]:
    """Angular panels for the triangles below and above the diagonal, graded
    geometrically (ratio at most 3) towards the pole of the far edge `r(theta)`, so
    Gauss-Legendre converges at the same rate for every aspect ratio."""
    theta_star = float(np.arctan(beta))
    above = math.log(0.5 * math.pi / theta_star) / math.log(3.0)
    below = math.log(0.5 * math.pi / (0.5 * math.pi - theta_star)) / math.log(3.0)
    return max(1, math.ceil(below - 1e-9)), max(1, math.ceil(above - 1e-9))


def gauss_unit(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on `[0, 1]`."""
    x, w = np.polynomial.legendre.leggauss(order)
    return 0.5 * (x + 1.0), 0.5 * w


def _graded_panels(start, end, panels: int, x, w):
    """Gauss points and weights on `[start, end]` in `panels` panels, breakpoints
    `start * q^k`, `q = (end / start)^(1/panels)`."""
    ratio = (end / start) ** (1.0 / panels)
    k = as_real(jnp.arange(panels + 1))
    edges = start * ratio**k
    lo, length = edges[:-1, None], (edges[1:] - edges[:-1])[:, None]
    return (lo + length * x[None, :]).reshape(-1), (length * w[None, :]).reshape(-1)


def _polar_rule(beta, order: int, panels: tuple[int, int]):
    """Polar Gauss-Legendre `(u, v, weights)` for `int int g(u, v) / r du dv` on the
    quadrant `[0, 1] x [0, beta]`, two triangles split at the diagonal."""
    x, w = (jnp.asarray(z) for z in gauss_unit(order))
    half_pi = 0.5 * jnp.pi
    theta_star = jnp.arctan(beta)
    # Below the diagonal: theta in [0, theta*], r in [0, 1/cos(theta)]; graded in
    # phi = pi/2 - theta towards phi* = pi/2 - theta*.
    phi1, wth1 = _graded_panels(half_pi - theta_star, half_pi, panels[0], x, w)
    th1 = half_pi - phi1
    rmax1 = 1.0 / jnp.cos(th1)
    # Above: theta in [theta*, pi/2], r in [0, beta/sin(theta)], graded towards theta*.
    th2, wth2 = _graded_panels(theta_star, half_pi, panels[1], x, w)
    rmax2 = beta / jnp.sin(th2)
    th = jnp.concatenate([th1, th2])
    rmax = jnp.concatenate([rmax1, rmax2])
    wth = jnp.concatenate([wth1, wth2])
    r = rmax[:, None] * x[None, :]
    u = (r * jnp.cos(th)[:, None]).reshape(-1)
    v = (r * jnp.sin(th)[:, None]).reshape(-1)
    weights = ((wth * rmax)[:, None] * w[None, :]).reshape(-1)
    return u, v, weights


def parity_pairs(n: int):
    """`(p, q, index, mask)`: the pairs `p <= q` of equal parity (1-based), the pair of
    each `(p, q)` or `(q, p)`, and 1 where `p + q` is even."""
    pairs = [(i, j) for i in range(1, n + 1) for j in range(i, n + 1, 2)]
    lookup = {pair: k for k, pair in enumerate(pairs)}
    index = np.zeros((n, n), dtype=np.int32)
    mask = np.zeros((n, n))
    for i in range(1, n + 1):
        for j in range(1, n + 1):
            if (i + j) % 2 == 0:
                index[i - 1, j - 1] = lookup[(min(i, j), max(i, j))]
                mask[i - 1, j - 1] = 1.0
    p = np.array([pq[0] for pq in pairs])
    q = np.array([pq[1] for pq in pairs])
    return p, q, index, mask


def _unit_matrix_impl(beta, n1: int, n2: int, order: int, panels: tuple[int, int]):
    u, v, weights = _polar_rule(beta, order, panels)
    px, qx, ix, mx = parity_pairs(n1)
    py, qy, iy, my = parity_pairs(n2)
    msx, mcx = (jnp.asarray(m, dtype=weights.dtype) for m in _correlation_coefficients(px, qx, n1))
    msy, mcy = (jnp.asarray(m, dtype=weights.dtype) for m in _correlation_coefficients(py, qy, n2))
    fx = _correlation_basis(u, n1)  # x-side L = 1: t = u
    fy = _correlation_basis(v / beta, n2)
    # Every correlation is a fixed combination of the basis functions, so the
    # quadrature reduces to one small Gram matrix g = fx W fy^T (2 n1 x 2 n2):
    # sx = msx fx, cx = mcx fx, sy = beta msy fy, cy = mcy fy / beta, and
    # (cx W) sy^T + (sx W) cy^T = beta mcx g msy^T + msx g mcy^T / beta.
    g = (fx * weights[None, :]) @ fy.T
    # Folded quadrants: -(1/4 pi) * 4 = -(1/pi).
    pair_matrix = -(1.0 / jnp.pi) * (beta * (mcx @ g @ msy.T) + (msx @ g @ mcy.T) / beta)
    full = pair_matrix[ix[:, :, None, None], iy[None, None, :, :]]
    full = full * (mx[:, :, None, None] * my[None, None, :, :])
    # (i, l, j, m) -> (i, j, l, m): row (i, j), column (l, m).
    return full.transpose(0, 2, 1, 3).reshape(n1 * n2, n1 * n2)


# Aspect ratios b/a accepted for concrete sides (and their inverses).
MIN_ASPECT = 1e-3

# Panels used when the aspect ratio is traced (unknown at trace time): enough for
# 1/50 <= b/a <= 50; the grading is continuous in b/a, so extra panels only cost.
TRACED_PANELS = (4, 4)
# One panel a side is `panel_counts`' choice for tan(pi/6) <= b/a <= tan(pi/3); a
# traced aspect ratio there takes it by `lax.cond`.
_ONE_PANEL = (math.tan(math.pi / 6), math.tan(math.pi / 3))


def _derivatives(beta, n1: int, n2: int, order: int, panels: tuple[int, int], last: int):
    """`(U, dU/dbeta, ..., d^last U/dbeta^last)` by nested forward mode."""
    if last == 0:
        return (_unit_matrix_impl(beta, n1, n2, order, panels),)
    primal, tangent = jax.jvp(
        lambda b: _derivatives(b, n1, n2, order, panels, last - 1), (beta,), (jnp.ones_like(beta),)
    )
    return primal + (tangent[-1],)


@functools.cache
def _batchable_derivatives(n1: int, n2: int, order: int, first: int, last: int):
    """Derivatives `first ... last` of the unit matrix in the aspect ratio for `beta`
    of any shape, as a `custom_vmap` function: under `jax.vmap` it runs a `lax.map` on
    CPU (each design on its own `lax.cond` branch, not a select of both) and the
    vectorised select elsewhere. Differentiated through `_forward`."""
    single, vectorised = _panel_functions(n1, n2, order, first, last)

    @jax.custom_batching.custom_vmap
    def derivatives(beta):
        if beta.ndim == 0:
            return single(beta)
        flat = beta.reshape(-1)
        out = jax.lax.platform_dependent(
            flat, cpu=lambda b: jax.lax.map(single, b), default=vectorised,
        )
        return tuple(x.reshape(beta.shape + x.shape[1:]) for x in out)

    @derivatives.def_vmap
    def _rule(axis_size, in_batched, beta):
        del axis_size, in_batched  # one argument, so batched, batch axis in front
        out = derivatives(beta)
        return out, tuple(True for _ in out)

    return derivatives


def _panel_functions(n1: int, n2: int, order: int, first: int, last: int):
    """`(single, vectorised)`: derivatives `first ... last` of the unit matrix for one
    aspect ratio (panels by `lax.cond`) and for a 1-D batch (`jax.vmap` of it)."""

    def panel_branch(panels):
        return lambda b: _derivatives(b, n1, n2, order, panels, last)[first:]

    def single(beta):
        lo, hi = _ONE_PANEL
        return jax.lax.cond((beta >= lo) & (beta <= hi), panel_branch((1, 1)),
                            panel_branch(TRACED_PANELS), beta)

    return single, jax.vmap(single)


@functools.partial(jax.custom_jvp, nondiff_argnums=(1, 2, 3, 4, 5, 6))
def _forward(beta, n1: int, n2: int, order: int, panels, first: int, last: int):
    """Derivatives `first ... last` of the unit matrix in the aspect ratio, with
    `panels` a side, or picked per `beta` (`_batchable_derivatives`) for None."""
    if panels is None:
        return _batchable_derivatives(n1, n2, order, first, last)(beta)
    return _derivatives(beta, n1, n2, order, panels, last)[first:]


@_forward.defjvp
def _forward_jvp(n1, n2, order, panels, first, last, primals, tangents):
    # Forward mode in the aspect ratio: the tangent is linear in dbeta, so reverse
    # mode transposes a product instead of the whole quadrature; the next derivative
    # comes from this same rule.
    (beta,), (dbeta,) = primals, tangents
    both = _forward(beta, n1, n2, order, panels, first, last + 1)
    return both[:-1], tuple(d * dbeta for d in both[1:])


@functools.partial(jax.jit, static_argnums=(1, 2, 3, 4))
def _unit_matrix(beta, n1: int, n2: int, order: int, panels) -> Float[Array, "n n"]:
    """The matrix for the plate `[0, 1] x [0, beta]` (`n = n1 * n2`), with `panels` a side,
    or None for a traced aspect ratio (one panel a side or `TRACED_PANELS`)."""
    return _forward(beta, n1, n2, order, panels, 0, 0)[0]


def aspect_ratio(a, b) -> tuple[bool, Array, Array]:
    """`(host, a, b / a)` of checked side lengths: `host` for concrete scalars, whose
    `a` and `beta` are then NumPy values (no eager programs) of the default dtype.

    **Raises:** `ValueError` for a non-positive `a` or `b`, or a concrete aspect ratio
    outside `[MIN_ASPECT, 1 / MIN_ASPECT]`."""
    check_positive("a", a, "m")
    check_positive("b", b, "m")
    dtype = jax.dtypes.canonicalize_dtype(float)
    host = is_concrete((a, b)) and np.ndim(a) == 0 and np.ndim(b) == 0
    if not host:
        return False, as_real(a), as_real(b) / as_real(a)
    a, beta = np.asarray(a, dtype=dtype), np.asarray(b, dtype=dtype) / np.asarray(a, dtype)
    if not MIN_ASPECT <= float(beta) <= 1 / MIN_ASPECT:
        raise ValueError(
            f"the aspect ratio b / a = {float(beta):.3g} (`a` = {float(a):.3g} m, `b` = "
            f"{float(np.asarray(b)):.3g} m) is outside [{MIN_ASPECT:g}, "
            f"{1 / MIN_ASPECT:g}]: the quadratures are verified for 1/30 to 30 and the "
            "modes of such a strip do not resolve it. Check the side lengths (SI units, m)."
        )
    return True, a, beta


@functools.lru_cache(maxsize=64)
def cached_unit_matrix(unit_matrix, beta: float, dtype, *args):
    """`unit_matrix(beta, *args)` for a concrete aspect ratio, kept (`dtype` is part of
    the key: float32 and float64 results differ)."""

    def compute():
        return unit_matrix(to_device(np.asarray(beta, dtype=dtype)), *args)

    unit = compute()
    if isinstance(unit, jax.core.Tracer):
        # first asked for inside a trace: the cache must hold the matrix, not a tracer
        with jax.ensure_compile_time_eval():
            unit = compute()
    return unit


def hypersingular_matrix(
    a, b, n1: int, n2: int | None = None, *, order: int | None = None
) -> Float[Array, "n1*n2 n1*n2"]:
    """Galerkin matrix of the hypersingular operator on the plate `[0, a] x [0, b]`.

    `A[p, q] = (1/4 pi) f.p. int_S int_S psi_p(x) psi_q(xi) / |x - xi|^3 dS dS`,
    `psi_(i,j) = sin(i pi x / a) sin(j pi y / b)`, mode `(i, j)` (1-based) at index
    `(i - 1) * n2 + (j - 1)`, by polar Gauss-Legendre quadrature of the weak form
    (module docstring). Symmetric, negative definite, units of length, `A(s a, s b) = s
    A(a, b)`; differentiable in `a` and `b`. Concrete inputs are cached by aspect ratio,
    mode counts and order.

    **Arguments:**

    - `a`, `b`: plate side lengths (m).
    - `n1`: sine modes along `x`; `n2`: along `y` (default `n1`).
    - `order`: Gauss points per direction on each triangle; default `default_order(n1,
      n2)`, which reaches round-off (1e-13 to 2e-12 relative to the largest entry).

    **Returns:** array of shape `(n1 * n2, n1 * n2)`.

    **Raises:** `ValueError` for non-positive or non-finite `a`, `b`, mode counts
    below 1, an aspect ratio `b / a` outside `[1e-3, 1e3]`, or an `order` of at most
    `max(n1, n2)` (`check_order`; it warns below `2 max(n1, n2) + 6`).
    """
    n1 = check_mode_count("n1", n1)
    n2 = n1 if n2 is None else check_mode_count("n2", n2)
    if order is None:
        order = default_order(n1, n2)
    order = check_order(check_count("order", order, "Gauss points per direction"), n1, n2)
    host, a, beta = aspect_ratio(a, b)
    if host:
        unit = cached_unit_matrix(_unit_matrix, float(beta), a.dtype, n1, n2, order,
                                  panel_counts(float(beta)))
        return jnp.asarray(a * np.asarray(unit), dtype=a.dtype)
    return a * _unit_matrix(beta, n1, n2, order, None)
