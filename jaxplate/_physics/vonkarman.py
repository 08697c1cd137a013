"""The von Karman membrane terms: cubic (plate) and quadratic/linear (shallow shell).

For `w = sum theta_ij psi_ij`, `psi_ij = sin(i pi x/a) sin(j pi y/b)`, the Airy
stress function `F` solves the compatibility equation (von Karman 1910;
Marguerre/Donnell form for a shallow shell, Chia 1980, "Nonlinear analysis of
plates", ch. 1 and 6)

    (1/(E h)) lap^2 F = w_xy^2 - w_xx w_yy - kx w_yy - ky w_xx,

and loads the plate through

    D lap^2 w + rho h w_tt = q + L(F, w) + kx F_yy + ky F_xx,
    L(F, w) = F_yy w_xx - 2 F_xy w_xy + F_xx w_yy.

The Galerkin restoring force is `R_nm = -int int (L(F, w) + kx F_yy + ky F_xx)
psi_nm dx dy`, so the ROM reads `Ms theta'' + Ks theta + R(theta) = Q`.

Membrane of any plate. The equations below are written for the isotropic
membrane (`E h`, `nu`). For any [`jaxplate.AbstractPlate`][] the membrane is
that of its stiffness `A = plate.membrane_stiffness()`, taken as specially
orthotropic: with `a* = inv(A)` the compatibility operator is
`a*22 F_xxxx + (2 a*12 + a*66) F_xxyy + a*11 F_yyyy` (Lekhnitskii 1968,
"Anisotropic plates", sec. 27; Chia 1980, ch. 5), which maps each
`cos(alpha x) cos(beta y)` and `sin sin` to itself, so every `E h / k^4` below
becomes the Airy factor `g = 1 / (a*22 alpha^4 + (2 a*12 + a*66) alpha^2 beta^2
+ a*11 beta^4)` (`structure.airy_factor`; isotropic: `E h / k^4`), and the
immovable-edge forces are `(Nx, Ny) = [[A11, A12], [A12, A22]] (ex, ey)` with
potential `(a b/2)(A11 ex^2 + 2 A12 ex ey + A22 ey^2)`. The shear couplings
`A16`, `A26` are neglected (zero for isotropic plates and balanced laminates;
with them a Fourier component of `F` would couple to its `sin cos` partners):
`vonkarman_terms` warns for a concrete plate whose `A16`, `A26` are not ~0. The
bending side (`Ks`, with the full `D` of a laminate) is the plate's own
`stiffness_matrix`; a variable-thickness plate enters here with its mean
membrane stiffness.

Sign conventions. `w`, `q` and the curvatures share the `+z` axis: `kx`, `ky`
are the second derivatives of the initial rise `z0(x, y)` of the middle surface,
`kx = z0_xx`, `ky = z0_yy` (Marguerre's `2 z0_xy w_xy - z0_xx w_yy - z0_yy w_xx`
with `z0_xy = 0` gives the source above), i.e. `kx > 0` when the centre of
curvature lies on the `+z` side. Equivalently Donnell's strains
`eps_x = u_x + w_x^2/2 - kx w`, `eps_y = v_y + w_y^2/2 - ky w`,
`gamma = u_y + v_x + w_x w_y` (Ventsel & Krauthammer 2001, shallow shells, with
`k1 = kx`, `k2 = ky`). `F` gives the membrane forces `Nx = F_yy`, `Ny = F_xx`,
`Nxy = -F_xy` (positive in tension).

The stress function (the seed's particular solution `F_p`):

- the quadratic source `S_c = w_xy^2 - w_xx w_yy` is a finite cosine series
  `sum S_pq cos(p pi x/a) cos(q pi y/b)`, `p = 0..2 nx`, `q = 0..2 ny` (for
  `nx x ny` sine modes; `Ns x Ns` is `nx = ny = Ns`), with `S_00 = 0`
  (it integrates to zero on a simply supported plate), so
  `F_c = E h sum S_pq / k_pq^4 cos cos`, `k_pq^2 = (p pi/a)^2 + (q pi/b)^2`
  (Chu & Herrmann 1956; Chia 1980, ch. 3).
- the linear shell source `-kx w_yy - ky w_xx = sum c_ij theta_ij psi_ij`,
  `c_ij = kx (j pi/b)^2 + ky (i pi/a)^2`, is a sine series with the Navier
  solution `F_s = E h sum c_ij theta_ij / k_ij^4 psi_ij` (Navier solution of
  the shallow shell with shear-diaphragm edges).

Edges (in-plane conditions):

- `"movable"`: `F = F_p`. Cosine `F_c` has `F_xy = 0` on every edge (no shear)
  and no net normal force on any edge; the edges stay straight (see below).
- `"immovable"` (plates only): add uniform forces, `F_g = Nx y^2/2 + Ny x^2/2`.
  The mean strains follow from the Airy forces,
  `int int eps_x = a b (Nx - nu Ny)/(E h)` (the `F_c` terms integrate to
  `[F_c,y]` and `[F_c,x]`, zero on the edges), and from the kinematics,
  `int int eps_x = int int (u_x + w_x^2/2)`. Zero mean displacement between
  opposite edges, `int int u_x = int int v_y = 0`, gives
  `Nx - nu Ny = E h ex`, `Ny - nu Nx = E h ey` with
  `ex = (1/(a b)) int int w_x^2/2 = (1/8) sum theta_ij^2 (i pi/a)^2` (and `ey`
  alike), so `Nx = E h (ex + nu ey)/(1 - nu^2)`, `Ny = E h (ey + nu ex)/(1 - nu^2)`
  (Chu & Herrmann 1956). The x-average of the compatibility equation shows that
  `u(a, y) - u(0, y)` does not depend on `y` for the cosine `F_c`, so the edges
  stay straight and the averaged condition holds pointwise. Their load is
  `Nx w_xx + Ny w_yy`, i.e. `R += (a b/4) (Nx (i pi/a)^2 + Ny (j pi/b)^2) theta`.

Potential. For a plate `R = grad U`, `U = (E h/2) sum_pq n_pq S_pq^2/k_pq^4
(+ (a b E h/(2 (1 - nu^2))) (ex^2 + 2 nu ex ey + ey^2) for immovable edges)`,
`n_pq = int int cos^2 cos^2 = (a b/4)(1 + [p = 0])(1 + [q = 0])`: the identity
`int int F dS_c[w; v] = -int int L(F, w) v` holds for any `F` because every
boundary term carries a factor that vanishes on the edges. `U >= 0`.

Shells. With the two particular solutions above the strong form is not a
gradient: its quadratic part `-int int kx F_c,yy + ky F_c,xx` pairs the cosine
`F_c` with sine modes and breaks Betti's reciprocity by edge terms (the
multi-mode Jacobian is not symmetric). jaxplate uses the conservative form with
potential `U = 1/2 <F_c, S_c> + <F_s, S_c> + 1/2 <F_s, S_s>`, whose gradient is

    R = -int int (L(F_c + F_s, w) + kx F_s,yy + ky F_s,xx) psi_nm
        + (E h c_nm / k_nm^4) int int S_c psi_nm,

i.e. the strong form with the shell-load coupling of `F_c` replaced by its
reciprocal (edge terms of Betti's theorem dropped). The linear part is Navier's,
`K_nm = (a b/4) E h c_nm^2 / k_nm^4` on the diagonal; the cubic part is the
plate's. The shell `U` is not guaranteed non-negative.
"""

import functools
import math
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import check_finite, is_concrete
from .basis import canonical_modes, mode_shape
from .plate import AbstractPlate
from .structure import airy_factor, check_membrane

Edges = Literal["movable", "immovable"]
Method = Literal["auto", "dense", "matrix_free"]

_EDGES = ("movable", "immovable")
_METHODS = ("auto", "dense", "matrix_free")

#: `method="auto"` forms the dense tensor for `nx ny <= DENSE_MAX_MODES^2` modes.
#: From `benchmarks/bench_vonkarman.py` (per call inside a jitted loop, 2 CPU
#: cores): dense is faster for Ns <= 3, tied at Ns = 4 (0.5 MB tensor), and slower
#: from Ns = 5 on (3 MB, then 100x slower at Ns = 8); matrix-free is 0.44 ms at
#: Ns = 30. The dense cost is set by the number of modes `N = nx ny` (`N^4`).
DENSE_MAX_MODES = 4


# ----------------------------------------------------------------- validation


def _check_edges(edges) -> str:
    if edges not in _EDGES:
        raise ValueError(
            f"`edges` must be one of {_EDGES}, got {edges!r}. Use 'movable' for the "
            "seed's particular solution, 'immovable' to add the uniform membrane "
            "forces of edges held at zero mean in-plane displacement."
        )
    return edges


def _check_method(method) -> str:
    if method not in _METHODS:
        raise ValueError(f"`method` must be one of {_METHODS}, got {method!r}.")
    return method


def _check_curvature(curvature) -> tuple[Array, bool]:
    """Return `(kx, ky)` as a float array and whether shell terms are needed."""
    try:
        n = len(curvature)
    except TypeError:
        n = -1
    if n != 2:
        raise ValueError(f"`curvature` must be a pair `(kx, ky)` in 1/m, got {curvature!r}.")
    check_finite("curvature", curvature)
    if is_concrete(curvature):
        # On the host: no eagerly dispatched programs (iterating a JAX array slices it).
        dtype = jax.dtypes.canonicalize_dtype(float)
        items = np.asarray(curvature) if isinstance(curvature, jax.Array) else curvature
        parts = [np.asarray(c, dtype=dtype) for c in items]
        k = jnp.asarray(np.stack(parts), dtype=dtype)
    else:
        k = jnp.stack([jnp.asarray(c, dtype=float) for c in curvature])
    if k.shape != (2,):
        raise ValueError(f"`curvature` must hold two scalars `(kx, ky)`, got shape {k.shape}.")
    shell = not (is_concrete(k) and bool(np.all(np.asarray(k) == 0.0)))
    return k, shell


def _check_immovable_plate(edges: str, shell: bool, k: Array) -> Array:
    if edges == "immovable" and shell:
        if is_concrete(k):
            raise ValueError(
                "`edges='immovable'` is implemented for plates only (`curvature` "
                "must be (0, 0)): the Navier shell stress function carries mean "
                "in-plane strains that the uniform forces do not cancel "
                "consistently with a potential. Use edges='movable' for shells."
            )
        k = eqx.error_if(k, jnp.any(k != 0), "`edges='immovable'` needs `curvature == (0, 0)`.")
    return k


def _real_theta(name: str, theta) -> Array:
    """`theta` as a real array. Complex amplitudes are refused (the force is that of
    real deflections; a complex `theta` would silently give a complex force), and so
    are NaN or inf values when concrete."""
    if jnp.iscomplexobj(theta):
        raise ValueError(
            f"`{name}` must be real modal amplitudes (m), got dtype "
            f"{jnp.asarray(theta).dtype}; pass the real part if that is meant."
        )
    theta = jnp.asarray(theta)
    if is_concrete(theta) and not bool(jnp.all(jnp.isfinite(theta))):
        raise ValueError(f"`{name}` must be finite (no NaN or inf modal amplitudes).")
    return theta


def _theta_modes(theta) -> tuple[int, int]:
    """`(nx, ny)` of `theta` shaped `(nx, ny)` or flattened `(Ns^2,)` (square)."""
    shape = jnp.shape(theta)
    if len(shape) == 2 and shape[0] >= 1 and shape[1] >= 1:
        return shape[0], shape[1]
    if len(shape) == 1 and shape[0] >= 1:
        ns = math.isqrt(shape[0])
        if ns * ns == shape[0]:
            return ns, ns
    raise ValueError(
        f"`theta` must have shape (nx, ny) (streamwise x spanwise modes, each >= 1) or "
        f"(Ns*Ns,) for a square set, got shape {shape}; pass a rectangular set "
        "unflattened, as theta.reshape(nx, ny)."
    )


# ------------------------------------------------------------- shared physics


def _wavenumbers(plate: AbstractPlate, nx: int, ny: int) -> tuple[Array, Array]:
    """`(i pi/a, j pi/b)` for `i = 1..nx`, `j = 1..ny`."""
    i = np.arange(1, nx + 1, dtype=float)
    j = np.arange(1, ny + 1, dtype=float)
    return i * jnp.pi / plate.a, j * jnp.pi / plate.b


def _airy_cos(plate: AbstractPlate, nx: int, ny: int) -> Array:
    """The Airy factor `g_pq` (`E h / k_pq^4` isotropic; `airy_factor`) on the cosine
    indices `p = 0..2 nx`, `q = 0..2 ny`, `(0,0)` entry 0."""
    p = np.arange(0, 2 * nx + 1, dtype=float)
    q = np.arange(0, 2 * ny + 1, dtype=float)
    kx2 = jnp.broadcast_to(((p * jnp.pi / plate.a) ** 2)[:, None], (2 * nx + 1, 2 * ny + 1))
    ky2 = jnp.broadcast_to(((q * jnp.pi / plate.b) ** 2)[None, :], (2 * nx + 1, 2 * ny + 1))
    zero = np.zeros((2 * nx + 1, 2 * ny + 1), dtype=bool)
    zero[0, 0] = True
    return jnp.where(zero, 0.0, airy_factor(plate, jnp.where(zero, 1.0, kx2), ky2))


def _cos_norms(plate: AbstractPlate, nx: int, ny: int) -> Array:
    """`int int cos^2(p pi x/a) cos^2(q pi y/b) dx dy`."""
    fx = np.where(np.arange(2 * nx + 1) == 0, 2.0, 1.0)
    fy = np.where(np.arange(2 * ny + 1) == 0, 2.0, 1.0)
    return plate.a * plate.b / 4.0 * (fx[:, None] * fy[None, :])


@functools.cache
def _cos_sin_integrals(ns: int) -> np.ndarray:
    """`J[p, m] = int_0^pi cos(p t) sin(m t) dt`, `p = 0..2 Ns`, `m = 1..Ns`."""
    p = np.arange(0, 2 * ns + 1)[:, None]
    m = np.arange(1, ns + 1)[None, :]
    odd = (m + p) % 2 == 1
    den = np.where(odd, m * m - p * p, 1)
    return np.where(odd, 2.0 * m / den, 0.0)


def _shell_coefficients(plate: AbstractPlate, k: Array, nx: int, ny: int) -> tuple[Array, Array]:
    """`c_ij = kx beta_j^2 + ky alpha_i^2` and the Airy factor `g_ij` (`E h / k_ij^4`
    isotropic) on the sine modes."""
    al, be = _wavenumbers(plate, nx, ny)
    c = k[0] * (be**2)[None, :] + k[1] * (al**2)[:, None]
    a2 = jnp.broadcast_to((al**2)[:, None], (nx, ny))
    b2 = jnp.broadcast_to((be**2)[None, :], (nx, ny))
    return c, airy_factor(plate, a2, b2)


def _linear_diagonal(plate: AbstractPlate, k: Array, nx: int, ny: int) -> Array:
    """Navier stiffness `(a b/4) g_ij c_ij^2` (`g = E h / k^4`), shape `(nx, ny)`."""
    c, g = _shell_coefficients(plate, k, nx, ny)
    return plate.a * plate.b / 4.0 * c**2 * g


def _mean_strains(plate: AbstractPlate, theta: Array) -> tuple[Array, Array]:
    """`ex, ey = (1/(a b)) int int w_x^2/2, w_y^2/2` (plate)."""
    al, be = _wavenumbers(plate, *theta.shape)
    t2 = theta**2
    return jnp.sum(t2 * (al**2)[:, None]) / 8.0, jnp.sum(t2 * (be**2)[None, :]) / 8.0


def _immovable_forces(plate: AbstractPlate, theta: Array) -> tuple[Array, Array]:
    """`(Nx, Ny) = [[A11, A12], [A12, A22]] (ex, ey)`."""
    ex, ey = _mean_strains(plate, theta)
    a = plate.membrane_stiffness()
    return a[0, 0] * ex + a[0, 1] * ey, a[0, 1] * ex + a[1, 1] * ey


def _immovable_force(plate: AbstractPlate, theta: Array) -> Array:
    al, be = _wavenumbers(plate, *theta.shape)
    nx, ny = _immovable_forces(plate, theta)
    ab4 = plate.a * plate.b / 4.0
    return ab4 * (nx * (al**2)[:, None] + ny * (be**2)[None, :]) * theta


def _immovable_potential(plate: AbstractPlate, theta: Array) -> Array:
    ex, ey = _mean_strains(plate, theta)
    a = plate.membrane_stiffness()
    c = 0.5 * plate.a * plate.b
    return c * (a[0, 0] * ex**2 + 2.0 * a[0, 1] * ex * ey + a[1, 1] * ey**2)


# ----------------------------------------------------- matrix-free (spectral)


@functools.cache
def _grid_tables(ns: int) -> dict[str, np.ndarray]:
    """Exact transforms of one direction with `ns` sine modes, on `t_j = j pi / M`,
    `j = 0..M`, `M = 2 ns + 1` (`x` uses `nx`, `y` uses `ny`).

    `M > 2 ns` makes the trapezoidal rule exact for every product that occurs:
    the cosine analysis of `S_c` (degree `<= 2 ns`, times `cos(p t)`, `p <= 2 ns`)
    and the sine projection of `L(F_c, w)` (degree `<= 3 ns`, times `sin(m t)`,
    `m <= ns`) only meet `cos(r t)` with `0 < r <= 4 ns < 2 M`, which the rule
    integrates exactly (no aliasing). The 2-D products separate, so each
    direction's rule is exact on its own.
    """
    m = 2 * ns + 1
    t = np.arange(m + 1) * np.pi / m
    wts = np.full(m + 1, np.pi / m)
    wts[[0, -1]] *= 0.5
    i = np.arange(1, ns + 1)
    p = np.arange(0, 2 * ns + 1)
    cos_norm = np.where(p == 0, 1.0 / np.pi, 2.0 / np.pi)
    return {
        "sin_i": np.sin(np.outer(t, i)),  # (M+1, Ns)
        "cos_i": np.cos(np.outer(t, i)),
        "cos_p": np.cos(np.outer(t, p)),  # (M+1, P)
        "sin_p": np.sin(np.outer(t, p)),
        # cosine coefficients: f_p = (2/pi)/(1+[p=0]) int_0^pi f cos(p t) dt
        "dct": cos_norm[:, None] * np.cos(np.outer(p, t)) * wts[None, :],
        # int_0^pi f sin(m t) dt
        "dst": np.sin(np.outer(i, t)) * wts[None, :],
        "J": _cos_sin_integrals(ns),
    }


def _tables(theta) -> tuple[dict, dict]:
    """The `x` and `y` grid tables of `theta` shaped `(nx, ny)`."""
    return _grid_tables(theta.shape[0]), _grid_tables(theta.shape[1])


def _w_second_derivatives(plate, theta, tab):
    tx, ty = tab
    al, be = _wavenumbers(plate, *theta.shape)
    wxx = -tx["sin_i"] @ ((al**2)[:, None] * theta) @ ty["sin_i"].T
    wyy = -tx["sin_i"] @ (theta * (be**2)[None, :]) @ ty["sin_i"].T
    wxy = tx["cos_i"] @ (al[:, None] * theta * be[None, :]) @ ty["cos_i"].T
    return wxx, wyy, wxy


def _mf_source(plate, theta, tab):
    """Grid derivatives of `w` and the cosine coefficients `S_pq` of `S_c`."""
    wxx, wyy, wxy = _w_second_derivatives(plate, theta, tab)
    s = wxy**2 - wxx * wyy
    return (wxx, wyy, wxy), tab[0]["dct"] @ s @ tab[1]["dct"].T


def _cos_pair_wavenumbers(plate, nx, ny):
    p = np.arange(0, 2 * nx + 1, dtype=float)
    q = np.arange(0, 2 * ny + 1, dtype=float)
    return p * jnp.pi / plate.a, q * jnp.pi / plate.b


def _mf_cubic(plate: AbstractPlate, theta: Array, edges: str) -> Array:
    nx, ny = theta.shape
    tab = tx, ty = _tables(theta)
    (wxx, wyy, wxy), s_hat = _mf_source(plate, theta, tab)
    f_hat = s_hat * _airy_cos(plate, nx, ny)
    px, qy = _cos_pair_wavenumbers(plate, nx, ny)
    fxx = -tx["cos_p"] @ ((px**2)[:, None] * f_hat) @ ty["cos_p"].T
    fyy = -tx["cos_p"] @ (f_hat * (qy**2)[None, :]) @ ty["cos_p"].T
    fxy = tx["sin_p"] @ (px[:, None] * f_hat * qy[None, :]) @ ty["sin_p"].T
    lfw = fyy * wxx - 2.0 * fxy * wxy + fxx * wyy
    scale = plate.a * plate.b / jnp.pi**2
    r = -scale * (tx["dst"] @ lfw @ ty["dst"].T)
    if edges == "immovable":
        r = r + _immovable_force(plate, theta)
    return r


def _mf_quadratic(plate: AbstractPlate, k: Array, theta: Array) -> Array:
    nx, ny = theta.shape
    tab = tx, ty = _tables(theta)
    (wxx, wyy, wxy), s_hat = _mf_source(plate, theta, tab)
    al, be = _wavenumbers(plate, nx, ny)
    c, g = _shell_coefficients(plate, k, nx, ny)
    phi = g * c * theta  # F_s coefficients on the sine modes
    fxx = -tx["sin_i"] @ ((al**2)[:, None] * phi) @ ty["sin_i"].T
    fyy = -tx["sin_i"] @ (phi * (be**2)[None, :]) @ ty["sin_i"].T
    fxy = tx["cos_i"] @ (al[:, None] * phi * be[None, :]) @ ty["cos_i"].T
    lfw = fyy * wxx - 2.0 * fxy * wxy + fxx * wyy  # a cosine series, degree 2 n
    l_hat = tx["dct"] @ lfw @ ty["dct"].T
    jx, jy = tx["J"], ty["J"]
    scale = plate.a * plate.b / jnp.pi**2
    proj_l = scale * (jx.T @ l_hat @ jy)  # int int L(F_s, w) psi_nm
    proj_s = scale * (jx.T @ s_hat @ jy)  # int int S_c psi_nm
    return -proj_l + g * c * proj_s


def _mf_potential(plate: AbstractPlate, k: Array, theta: Array, edges: str, shell: bool):
    nx, ny = theta.shape
    tab = tx, ty = _tables(theta)
    _, s_hat = _mf_source(plate, theta, tab)
    w = _cos_norms(plate, nx, ny) * _airy_cos(plate, nx, ny)
    u = 0.5 * jnp.sum(w * s_hat**2)
    if edges == "immovable":
        u = u + _immovable_potential(plate, theta)
    if shell:
        c, g = _shell_coefficients(plate, k, nx, ny)
        proj_s = plate.a * plate.b / jnp.pi**2 * (tx["J"].T @ s_hat @ ty["J"])
        u = u + jnp.sum(g * c * theta * proj_s)
        u = u + 0.5 * jnp.sum(_linear_diagonal(plate, k, nx, ny) * theta**2)
    return u


# ------------------------------------------------------------- dense tensors


@functools.cache
def _pair_tables(ns: int):
    """For 1-D pairs `(i, k)`: indices `|i-k|`, `i+k` and the signs of `-` part.

    `cos_i cos_k = (C_|i-k| + C_i+k)/2` and `sin_i sin_k = (C_|i-k| - C_i+k)/2`.
    """
    i = np.arange(1, ns + 1)
    idx = np.stack([np.abs(i[:, None] - i[None, :]), i[:, None] + i[None, :]])
    plus = np.full((2, ns, ns), 0.5)
    minus = np.stack([np.full((ns, ns), 0.5), np.full((ns, ns), -0.5)])
    return idx, plus, minus


def _dense_source_matrices(plate: AbstractPlate, nx: int, ny: int):
    """`S_pq = theta^T G_pq theta`: dense `G` `(P, Q, N, N)` and its sparse form.

    The sparse form lists, for each pair `(a, b)` of flattened modes, the four
    cosine indices `(p_s, q_t)` that it feeds and the values there.
    """
    al, be = _wavenumbers(plate, nx, ny)
    idx_x, plus_x, minus_x = _pair_tables(nx)
    idx_y, plus_y, minus_y = _pair_tables(ny)
    n = nx * ny
    four = (nx, ny, nx, ny)
    # values for combo (s, t): x pair (i, k) with index idx[s], y pair (j, l) idx[t]
    axk = al[:, None] * al[None, :]  # alpha_i alpha_k
    byl = be[:, None] * be[None, :]
    a2i = jnp.broadcast_to((al**2)[:, None], (nx, nx))  # alpha_i^2 over (i, k)
    a2k = a2i.T
    b2j = jnp.broadcast_to((be**2)[:, None], (ny, ny))  # beta_j^2 over (j, l)
    b2l = b2j.T
    vals, pidx, qidx = [], [], []
    for s in range(2):
        for t in range(2):
            xp, xm = plus_x[s] * axk, minus_x[s]
            yp, ym = plus_y[t] * byl, minus_y[t]
            v = jnp.einsum("ik,jl->ijkl", xp, yp) - 0.5 * (
                jnp.einsum("ik,jl->ijkl", xm * a2i, ym * b2l)
                + jnp.einsum("ik,jl->ijkl", xm * a2k, ym * b2j)
            )
            vals.append(v.reshape(n, n))
            pi_ = np.broadcast_to(idx_x[s][:, None, :, None], four)
            qi_ = np.broadcast_to(idx_y[t][None, :, None, :], four)
            pidx.append(pi_.reshape(n, n))
            qidx.append(qi_.reshape(n, n))
    g = jnp.zeros((2 * nx + 1, 2 * ny + 1, n, n), dtype=vals[0].dtype)
    ab = np.indices((n, n))
    for v, pi_, qi_ in zip(vals, pidx, qidx):
        g = g.at[pi_, qi_, ab[0], ab[1]].add(v)
    return g, vals, pidx, qidx


def _dense_cubic_tensor(plate: AbstractPlate, nx: int, ny: int, edges: str) -> Array:
    n = nx * ny
    g, vals, pidx, qidx = _dense_source_matrices(plate, nx, ny)
    wg = (_cos_norms(plate, nx, ny) * _airy_cos(plate, nx, ny))[:, :, None, None] * g
    m = jnp.zeros((n, n, n, n), dtype=g.dtype)
    for v, pi_, qi_ in zip(vals, pidx, qidx):
        m = m + v[:, :, None, None] * wg[pi_, qi_]
    # U = (1/2) M q^4 = (1/4) T q^4 with T = 2 Sym(M) (the Airy factor is in M)
    t = (2.0 / 3.0) * (m + m.transpose(0, 2, 1, 3) + m.transpose(0, 2, 3, 1))
    if edges == "immovable":
        al, be = _wavenumbers(plate, nx, ny)
        ax = jnp.broadcast_to((al**2)[:, None] / 8.0, (nx, ny)).reshape(n)
        ay = jnp.broadcast_to((be**2)[None, :] / 8.0, (nx, ny)).reshape(n)
        am = plate.membrane_stiffness()
        c = 0.5 * plate.a * plate.b
        wq = c * (
            am[0, 0] * ax[:, None] * ax[None, :]
            + am[0, 1] * (ax[:, None] * ay[None, :] + ay[:, None] * ax[None, :])
            + am[1, 1] * ay[:, None] * ay[None, :]
        )
        eye = jnp.eye(n, dtype=t.dtype)
        # U_g = sum_ab wq_ab q_a^2 q_b^2; its symmetric quartic tensor, times 4
        t = t + (4.0 / 3.0) * (
            jnp.einsum("ab,cd,ac->abcd", eye, eye, wq)
            + jnp.einsum("ac,bd,ab->abcd", eye, eye, wq)
            + jnp.einsum("ad,bc,ab->abcd", eye, eye, wq)
        )
    return t


def _dense_quadratic_tensor(plate: AbstractPlate, k: Array, nx: int, ny: int) -> Array:
    """Symmetric `Q` with `<F_s, S_c> = (1/3) Q q^3`."""
    n = nx * ny
    _, vals, pidx, qidx = _dense_source_matrices(plate, nx, ny)
    jx, jy = _cos_sin_integrals(nx), _cos_sin_integrals(ny)
    # <psi_d, C_p C_q> = (a b/pi^2) J[p, m_d] J[q, n_d]
    jj = (plate.a * plate.b / jnp.pi**2) * jnp.einsum("pm,qn->pqmn", jx, jy).reshape(
        2 * nx + 1, 2 * ny + 1, n
    )
    h = jnp.zeros((n, n, n), dtype=vals[0].dtype)  # h[a, b, d] = <psi_d, G_ab>
    for v, pi_, qi_ in zip(vals, pidx, qidx):
        h = h + v[:, :, None] * jj[pi_, qi_]
    c, g = _shell_coefficients(plate, k, nx, ny)
    e = (g * c).reshape(n)
    t1 = e[:, None, None] * h.transpose(2, 0, 1)  # e_a H_a,bc
    return t1 + t1.transpose(1, 0, 2) + t1.transpose(1, 2, 0)


@functools.partial(jax.jit, static_argnames=("ns", "edges", "shell"))
def _dense_build(plate, k, ns, edges, shell):
    """`(T, Q, K)` for `ns` modes: an int (`ns x ns`) or a pair `(nx, ny)`."""
    nx, ny = mode_shape(ns)
    n = nx * ny
    t = _dense_cubic_tensor(plate, nx, ny, edges)
    if shell:
        q = _dense_quadratic_tensor(plate, k, nx, ny)
        lin = jnp.diag(_linear_diagonal(plate, k, nx, ny).reshape(n))
    else:
        q = None
        lin = jnp.zeros((n, n), dtype=t.dtype)
    return t, q, lin


# ------------------------------------------------------------------ public API


class VonKarmanTerms(eqx.Module):
    """The von Karman membrane terms of a Galerkin ROM, ready to evaluate.

    Built by [`jaxplate.vonkarman_terms`][]. For flattened modal coordinates
    `q` (index `(i-1)*ny + (j-1)`, shape `(N,)`, `N = nx ny`; `(nx, ny)` is also
    accepted and the output keeps the input's shape) the restoring force is
    `R(q) = K q + Q(q, q) + T(q, q, q)`, the gradient of the potential
    `U(q) = q.K.q/2 + Q q^3/3 + T q^4/4` (module docstring: Chu & Herrmann 1956,
    Chia 1980). For a plate `K = 0`, `Q = 0` and `U >= 0`.

    With `method="dense"` the fully symmetrised tensors are held
    (`cubic_tensor` `(N, N, N, N)`, `quadratic_tensor` `(N, N, N)`); with
    `"matrix_free"` nothing of size `N^4` is formed and every call samples the
    trigonometric products on an exact (dealiased) grid.

    `modes` is stored as `linear_model` stores it: `n` for a square `n x n` set,
    `(nx, ny)` otherwise; `mode_shape` is always the pair.

    The methods are jitted and check at run time that `q` is finite
    (`eqx.error_if`, naming theta). `check=False` skips that check (a non-finite
    `q` then gives a non-finite result): the reduced model passes it, so that the
    analyses' compiled programs hold no host callback and JAX's persistent
    compilation cache keeps them (their Newton and continuation solvers report
    non-finite residuals as failures).
    """

    plate: AbstractPlate
    curvature: Float[Array, "2"]
    cubic_tensor: Float[Array, "N N N N"] | None
    quadratic_tensor: Float[Array, "N N N"] | None
    linear_matrix: Float[Array, "N N"] | None
    modes: int | tuple[int, int] = eqx.field(static=True)
    edges: str = eqx.field(static=True)
    method: str = eqx.field(static=True)
    shell: bool = eqx.field(static=True)

    @property
    def mode_shape(self) -> tuple[int, int]:
        """`(nx, ny)`, streamwise x spanwise sine modes."""
        return mode_shape(self.modes)

    def _theta(self, q, check: bool = True) -> tuple[Array, tuple[int, ...]]:
        q = _real_theta("q", q)
        nx, ny = self.mode_shape
        if jnp.shape(q) not in ((nx * ny,), (nx, ny)):
            raise ValueError(
                f"`q` must have shape ({nx * ny},) or ({nx}, {ny}) for these terms, "
                f"got {q.shape}."
            )
        dtype = jnp.result_type(q.dtype, float)
        # The methods are jitted, so values are checked at run time, unless the
        # caller asks not to (`check=False`: a host callback, which JAX's persistent
        # compilation cache cannot keep, in every program that holds the terms).
        if check:
            q = eqx.error_if(q, ~jnp.all(jnp.isfinite(q)),
                             "`q` (the modal amplitudes theta) must be finite (no NaN or inf).")
        return q.astype(dtype).reshape(nx, ny), q.shape

    @property
    def linear(self) -> Float[Array, "N N"]:
        """Linear stiffness `K` `(N, N)` (Navier's shell term; zero for a plate)."""
        if self.linear_matrix is not None:
            return self.linear_matrix
        nx, ny = self.mode_shape
        if not self.shell:
            return jnp.zeros((nx * ny, nx * ny))
        return jnp.diag(_linear_diagonal(self.plate, self.curvature, nx, ny).ravel())

    def _linear_force(self, theta):
        if not self.shell:
            return jnp.zeros_like(theta)
        return _linear_diagonal(self.plate, self.curvature, *self.mode_shape) * theta

    @eqx.filter_jit
    def quadratic(self, q, *, check: bool = True) -> Array:
        """Quadratic force `Q(q, q)` (zero for a plate)."""
        theta, shape = self._theta(q, check)
        if not self.shell:
            return jnp.zeros(shape, theta.dtype)
        if self.method == "dense":
            flat = theta.reshape(-1)
            r = (self.quadratic_tensor @ flat) @ flat
        else:
            r = _mf_quadratic(self.plate, self.curvature, theta)
        return r.reshape(shape)

    @eqx.filter_jit
    def cubic(self, q, *, check: bool = True) -> Array:
        """Cubic force `T(q, q, q)` (the plate's von Karman term)."""
        theta, shape = self._theta(q, check)
        if self.method == "dense":
            flat = theta.reshape(-1)
            r = ((self.cubic_tensor @ flat) @ flat) @ flat
        else:
            r = _mf_cubic(self.plate, theta, self.edges)
        return r.reshape(shape)

    @eqx.filter_jit
    def __call__(self, q, *, check: bool = True) -> Array:
        """Total restoring force `R(q)`, same shape as `q`."""
        theta, shape = self._theta(q, check)
        r = self.cubic(theta, check=False) + self._linear_force(theta)
        if self.shell:
            r = r + self.quadratic(theta, check=False)
        return r.reshape(shape)

    @eqx.filter_jit
    def potential(self, q, *, check: bool = True) -> Float[Array, ""]:
        """The potential `U(q)` with `grad U = R` (membrane energy for a plate)."""
        theta, _ = self._theta(q, check)
        if self.method == "dense":
            flat = theta.reshape(-1)
            u = 0.25 * (((self.cubic_tensor @ flat) @ flat) @ flat) @ flat
            u = u + 0.5 * flat @ (self.linear @ flat)
            if self.shell:
                u = u + ((self.quadratic_tensor @ flat) @ flat) @ flat / 3.0
            return u
        return _mf_potential(self.plate, self.curvature, theta, self.edges, self.shell)

    @eqx.filter_jit
    def jacobian(self, q, *, check: bool = True) -> Float[Array, "N N"]:
        """Exact Jacobian `dR/dq` `(N, N)` (forward-mode autodiff), symmetric."""
        theta, _ = self._theta(q, check)
        flat = theta.reshape(-1)
        return jax.jacfwd(lambda x: self(x, check=False))(flat)


def vonkarman_terms(
    plate: AbstractPlate,
    modes,
    *,
    edges: Edges = "movable",
    curvature=(0.0, 0.0),
    method: Method = "auto",
) -> VonKarmanTerms:
    """Build the von Karman membrane terms for `modes x modes` (or `nx x ny`) sine modes.

    The dense tensor is the seed's `alpha^(n1,n2)_{lm r1r2 p1p2}` (Chu & Herrmann
    1956; Chia 1980), built from the exact cosine coefficients
    of the compatibility source and fully symmetrised, so that
    `U = T q^4/4` and `R = T q^3`; it has `N^4` entries, `N = nx ny`. The
    matrix-free variant holds only the plate and evaluates by exact grid
    transforms, `O(nx ny (nx + ny))` per call. Both agree to round-off. The
    terms are Galerkin in an orthogonal basis, so those of an `nx x ny` set are
    those of any larger set restricted to it. See the module docstring for the
    equations, sign conventions and edge conditions.

    **Arguments:**

    - `plate`: the plate, any [`jaxplate.AbstractPlate`][] (its membrane is taken
      as specially orthotropic: module docstring).
    - `modes`: `Ns` (an `Ns x Ns` set) or `(nx, ny)` (streamwise x spanwise),
      each `>= 1`.
    - `edges`: `"movable"` (the seed's `F = F_p`) or `"immovable"` (uniform
      membrane forces from zero mean in-plane edge displacement; plates only).
    - `curvature`: `(kx, ky)` of a shallow shell, 1/m (`kx = z0_xx`).
    - `method`: `"dense"`, `"matrix_free"`, or `"auto"` (dense for
      `nx ny <= DENSE_MAX_MODES^2`).

    **Returns:**

    A [`jaxplate.VonKarmanTerms`][].

    **Raises:**

    `ValueError` naming the argument for an unknown `edges` or `method`, a
    `modes` that is not a count `>= 1` or a pair of them, a non-finite or
    malformed `curvature`, or immovable edges on a curved shell.
    """
    modes = canonical_modes(modes)
    shape = mode_shape(modes)
    edges = _check_edges(edges)
    method = _check_method(method)
    k, shell = _check_curvature(curvature)
    k = _check_immovable_plate(edges, shell, k)
    check_membrane(plate)
    if method == "auto":
        method = "dense" if shape[0] * shape[1] <= DENSE_MAX_MODES**2 else "matrix_free"
    if method == "dense":
        t, q, lin = _dense_build(plate, k, modes, edges, shell)
    else:
        t = q = lin = None
    return VonKarmanTerms(
        plate=plate,
        curvature=k,
        cubic_tensor=t,
        quadratic_tensor=q,
        linear_matrix=lin,
        modes=modes,
        edges=edges,
        method=method,
        shell=shell,
    )


def vonkarman_force(
    plate: AbstractPlate,
    theta,
    *,
    edges: Edges = "movable",
    curvature=(0.0, 0.0),
    method: Method = "auto",
) -> Array:
    """Generalised von Karman restoring force `R(theta)` of a plate or shallow shell.

    `R_nm = -int int (L(F, w) + kx F_yy + ky F_xx) psi_nm dx dy` with the Airy
    function `F` of the compatibility equation (von Karman 1910; Chu & Herrmann
    1956; Chia 1980), in its conservative form for shells (module docstring).
    For a plate `R` is a homogeneous cubic; the single mode `(1, 1)` gives
    `R_11 = (a b/4)(E h pi^4/16)(1/a^4 + 1/b^4) theta^3`.

    jit-compatible and differentiable with respect to `theta`, the plate fields
    and `curvature`. `"auto"` evaluates matrix-free: forming the dense tensor for
    one call costs far more than the call.

    **Arguments:**

    - `plate`: the plate, any [`jaxplate.AbstractPlate`][] (its membrane is taken
      as specially orthotropic: module docstring).
    - `theta`: modal amplitudes `theta[i-1, j-1]`, shape `(nx, ny)`, or
      flattened `(Ns*Ns,)` for a square set, m.
    - `edges`, `curvature`, `method`: as in [`jaxplate.vonkarman_terms`][].

    **Returns:**

    `R`, N/m^2 times m^2 (a generalised force), same shape as `theta`.

    **Raises:**

    `ValueError` naming the argument for a `theta` not shaped `(nx, ny)` or
    `(Ns*Ns,)`, complex, or (concrete) not finite; under `jit` a non-finite
    `theta` raises at run time (`eqx.error_if`); or the errors of
    [`jaxplate.vonkarman_terms`][].
    """
    theta = _real_theta("theta", theta)
    shape = _theta_modes(theta)
    method = _check_method(method)
    if method == "auto":
        method = "matrix_free"
    terms = vonkarman_terms(plate, shape, edges=edges, curvature=curvature, method=method)
    force = terms(theta)
    if is_concrete(force) and not bool(jnp.all(jnp.isfinite(force))):
        raise ValueError(
            "the von Karman force is not finite for a finite `theta`: check the plate "
            "(`a`, `b`, `h`, `E` in SI units; extreme values overflow)."
        )
    return force
