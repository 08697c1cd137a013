"""The matrix-free von Karman terms: exact (dealiased) grid transforms at every call.

Nothing of size `N^4` is formed: the compatibility source, the Airy function and
the Galerkin projection are evaluated by trigonometric sums on a grid that
integrates every product that occurs exactly, `O(nx ny (nx + ny))` per call (the
equations are those of `base.py`).
"""

import functools
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..plate import AbstractPlate
from ..structure import shell_coefficients
from .base import (
    AbstractVonKarmanTerms,
    airy_cos,
    cos_norms,
    cos_sin_integrals,
    cos_wavenumbers,
    immovable_force,
    immovable_potential,
    source_pairs,
    wavenumbers,
)


@functools.cache
def _grid_tables(ns: int) -> dict[str, np.ndarray]:
    """Exact transforms of one direction with `ns` sine modes, on `t_j = j pi / M`,
    `j = 0..M`, `M = 2 ns + 1`: the trapezoidal rule is exact for every product that
    occurs (only `cos(r t)` with `0 < r <= 4 ns < 2 M` meet it: no aliasing)."""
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
        "J": cos_sin_integrals(ns),
    }


def _tables(theta) -> tuple[dict, dict]:
    """The `x` and `y` grid tables of `theta` shaped `(nx, ny)`."""
    return _grid_tables(theta.shape[0]), _grid_tables(theta.shape[1])


def _w_second_derivatives(plate, theta, tab):
    tx, ty = tab
    al, be = wavenumbers(plate, *theta.shape)
    wxx = -tx["sin_i"] @ ((al**2)[:, None] * theta) @ ty["sin_i"].T
    wyy = -tx["sin_i"] @ (theta * (be**2)[None, :]) @ ty["sin_i"].T
    wxy = tx["cos_i"] @ (al[:, None] * theta * be[None, :]) @ ty["cos_i"].T
    return wxx, wyy, wxy


def _mf_source(plate, theta, tab):
    """Grid derivatives of `w` and the cosine coefficients `S_pq` of `S_c`."""
    wxx, wyy, wxy = _w_second_derivatives(plate, theta, tab)
    s = wxy**2 - wxx * wyy
    return (wxx, wyy, wxy), tab[0]["dct"] @ s @ tab[1]["dct"].T


def _mf_cubic(plate: AbstractPlate, theta: Array, edges: str) -> Array:
    nx, ny = theta.shape
    tab = tx, ty = _tables(theta)
    (wxx, wyy, wxy), s_hat = _mf_source(plate, theta, tab)
    f_hat = s_hat * airy_cos(plate, nx, ny)
    px, qy = cos_wavenumbers(plate, nx, ny)
    fxx = -tx["cos_p"] @ ((px**2)[:, None] * f_hat) @ ty["cos_p"].T
    fyy = -tx["cos_p"] @ (f_hat * (qy**2)[None, :]) @ ty["cos_p"].T
    fxy = tx["sin_p"] @ (px[:, None] * f_hat * qy[None, :]) @ ty["sin_p"].T
    lfw = fyy * wxx - 2.0 * fxy * wxy + fxx * wyy
    scale = plate.a * plate.b / jnp.pi**2
    r = -scale * (tx["dst"] @ lfw @ ty["dst"].T)
    if edges == "immovable":
        r = r + immovable_force(plate, theta)
    return r


def _mf_cubic_jacobian(plate: AbstractPlate, theta: Array) -> Array:
    """The Jacobian `(N, N)` of `_mf_cubic` with movable edges, the Hessian of `U = (1/2)
    sum_r w_r S_r^2` (`base.py`): with `S_r = theta^T G_r theta`, `4 (G theta)^T W
    (G theta) + 2 sum_r w_r S_r G_r`, `G` in its sparse form (`source_pairs`: four
    entries per pair of modes), where autodiff would push `N` tangents through the
    grid transforms."""
    nx, ny = theta.shape
    n, size = nx * ny, (2 * nx + 1) * (2 * ny + 1)
    vals, pidx, qidx = source_pairs(plate, nx, ny)
    rows = np.stack([p * (2 * ny + 1) + q for p, q in zip(pidx, qidx)])  # (4, N, N)
    slots = rows * n + np.arange(n)[None, :, None]  # entry (r, a) of G theta
    v = jnp.stack(vals)
    flat = theta.reshape(-1)
    g_theta = jax.ops.segment_sum((v * flat[None, None, :]).reshape(-1), slots.reshape(-1),
                                  size * n).reshape(size, n)
    w = (cos_norms(plate, nx, ny) * airy_cos(plate, nx, ny)).reshape(-1)
    ws = w * (g_theta @ flat)
    return 4.0 * (g_theta.T * w[None, :]) @ g_theta + 2.0 * jnp.sum(ws[rows] * v, axis=0)


def _mf_quadratic(plate: AbstractPlate, k: Array, theta: Array) -> Array:
    nx, ny = theta.shape
    tab = tx, ty = _tables(theta)
    (wxx, wyy, wxy), s_hat = _mf_source(plate, theta, tab)
    c, g = shell_coefficients(plate, k, (nx, ny))
    phi = g * c * theta  # F_s coefficients on the sine modes
    fxx, fyy, fxy = _w_second_derivatives(plate, phi, tab)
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
    w = cos_norms(plate, nx, ny) * airy_cos(plate, nx, ny)
    u = 0.5 * jnp.sum(w * s_hat**2)
    if edges == "immovable":
        u = u + immovable_potential(plate, theta)
    if shell:
        c, g = shell_coefficients(plate, k, (nx, ny))
        proj_s = plate.a * plate.b / jnp.pi**2 * (tx["J"].T @ s_hat @ ty["J"])
        u = u + jnp.sum(g * c * theta * proj_s)
    return u


class MatrixFreeVonKarmanTerms(AbstractVonKarmanTerms):
    """The von Karman terms evaluated by exact grid transforms (`method="matrix_free"`);
    see [`jaxplate.VonKarmanTerms`][]. Holds only the plate and the options."""

    plate: AbstractPlate
    curvature: Float[Array, "2"]
    modes: int | tuple[int, int] = eqx.field(static=True)
    edges: str = eqx.field(static=True)
    shell: bool = eqx.field(static=True)
    method: ClassVar[str] = "matrix_free"

    def cubic_force(self, theta):
        return _mf_cubic(self.plate, theta, self.edges)

    def quadratic_force(self, theta):
        return _mf_quadratic(self.plate, self.curvature, theta)

    def nonlinear_jacobian(self, theta):
        jac = _mf_cubic_jacobian(self.plate, theta)
        if self.edges == "immovable" or self.shell:  # small terms: autodiff
            def rest(x):
                x = x.reshape(theta.shape)
                r = immovable_force(self.plate, x) if self.edges == "immovable" else 0.0
                if self.shell:
                    r = r + self.quadratic_force(x)
                return jnp.ravel(r)

            jac = jac + jax.jacfwd(rest)(theta.reshape(-1))
        return jac

    def nonlinear_potential(self, theta):
        return _mf_potential(self.plate, self.curvature, theta, self.edges, self.shell)
