"""The dense von Karman terms: the seed's fully symmetrised tensors.

The cubic tensor is the seed's `alpha^(n1,n2)_{lm r1r2 p1p2}` (Chu & Herrmann 1956;
Chia 1980), built from the exact cosine coefficients of the compatibility source
(`base.py`) and symmetrised so that `U = T q^4/4` and `R = T q^3`; it has `N^4`
entries, `N = nx ny`, so it pays for small mode sets only (`DENSE_MAX_MODES`).
"""

import functools
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..basis import mode_shape
from ..plate import AbstractPlate
from ..structure import shell_coefficients
from .base import (
    AbstractVonKarmanTerms,
    airy_cos,
    cos_norms,
    cos_sin_integrals,
    source_pairs,
    wavenumbers,
)


def _dense_source_matrices(plate: AbstractPlate, nx: int, ny: int):
    """`S_pq = theta^T G_pq theta`: dense `G` `(P, Q, N, N)` and its sparse form
    (`source_pairs`)."""
    vals, pidx, qidx = source_pairs(plate, nx, ny)
    n = nx * ny
    g = jnp.zeros((2 * nx + 1, 2 * ny + 1, n, n), dtype=vals[0].dtype)
    ab = np.indices((n, n))
    for v, pi_, qi_ in zip(vals, pidx, qidx):
        g = g.at[pi_, qi_, ab[0], ab[1]].add(v)
    return g, vals, pidx, qidx


def _dense_cubic_tensor(plate: AbstractPlate, nx: int, ny: int, edges: str) -> Array:
    n = nx * ny
    g, vals, pidx, qidx = _dense_source_matrices(plate, nx, ny)
    wg = (cos_norms(plate, nx, ny) * airy_cos(plate, nx, ny))[:, :, None, None] * g
    m = jnp.zeros((n, n, n, n), dtype=g.dtype)
    for v, pi_, qi_ in zip(vals, pidx, qidx):
        m = m + v[:, :, None, None] * wg[pi_, qi_]
    # U = (1/2) M q^4 = (1/4) T q^4 with T = 2 Sym(M) (the Airy factor is in M)
    t = (2.0 / 3.0) * (m + m.transpose(0, 2, 1, 3) + m.transpose(0, 2, 3, 1))
    if edges == "immovable":
        al, be = wavenumbers(plate, nx, ny)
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
    jx, jy = cos_sin_integrals(nx), cos_sin_integrals(ny)
    # <psi_d, C_p C_q> = (a b/pi^2) J[p, m_d] J[q, n_d]
    jj = (plate.a * plate.b / jnp.pi**2) * jnp.einsum("pm,qn->pqmn", jx, jy).reshape(
        2 * nx + 1, 2 * ny + 1, n
    )
    h = jnp.zeros((n, n, n), dtype=vals[0].dtype)  # h[a, b, d] = <psi_d, G_ab>
    for v, pi_, qi_ in zip(vals, pidx, qidx):
        h = h + v[:, :, None] * jj[pi_, qi_]
    c, g = shell_coefficients(plate, k, (nx, ny))
    e = (g * c).reshape(n)
    t1 = e[:, None, None] * h.transpose(2, 0, 1)  # e_a H_a,bc
    return t1 + t1.transpose(1, 0, 2) + t1.transpose(1, 2, 0)


@functools.partial(jax.jit, static_argnames=("ns", "edges", "shell"))
def _dense_build(plate, k, ns, edges, shell):
    """`(T, Q)` for `ns` modes (an int, `ns x ns`, or a pair `(nx, ny)`); `Q` is
    None for a plate."""
    nx, ny = mode_shape(ns)
    t = _dense_cubic_tensor(plate, nx, ny, edges)
    q = _dense_quadratic_tensor(plate, k, nx, ny) if shell else None
    return t, q


class DenseVonKarmanTerms(AbstractVonKarmanTerms):
    """The von Karman terms as dense tensors (`method="dense"`); see
    [`jaxplate.VonKarmanTerms`][].

    **Fields** (besides the base's): `cubic_tensor` `T` `(N, N, N, N)` and
    `quadratic_tensor` `Q` `(N, N, N)` (None for a plate), fully symmetric.
    """

    plate: AbstractPlate
    curvature: Float[Array, "2"]
    cubic_tensor: Float[Array, "N N N N"]
    quadratic_tensor: Float[Array, "N N N"] | None
    modes: int | tuple[int, int] = eqx.field(static=True)
    edges: str = eqx.field(static=True)
    shell: bool = eqx.field(static=True)
    method: ClassVar[str] = "dense"

    def cubic_force(self, theta):
        flat = theta.reshape(-1)
        return (((self.cubic_tensor @ flat) @ flat) @ flat).reshape(theta.shape)

    def quadratic_force(self, theta):
        flat = theta.reshape(-1)
        return ((self.quadratic_tensor @ flat) @ flat).reshape(theta.shape)

    def nonlinear_potential(self, theta):
        flat = theta.reshape(-1)
        u = 0.25 * (((self.cubic_tensor @ flat) @ flat) @ flat) @ flat
        if self.shell:
            u = u + ((self.quadratic_tensor @ flat) @ flat) @ flat / 3.0
        return u


def dense_terms(plate: AbstractPlate, curvature, modes, edges: str,
                shell: bool) -> DenseVonKarmanTerms:
    """The `DenseVonKarmanTerms` of `plate` (arguments checked by `vonkarman_terms`)."""
    t, q = _dense_build(plate, curvature, modes, edges, shell)
    return DenseVonKarmanTerms(plate, curvature, t, q, modes, edges, shell)
