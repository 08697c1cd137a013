"""The von Karman membrane terms: cubic (plate) and quadratic/linear (shallow shell).

For `w = sum theta_ij psi_ij`, `psi_ij = sin(i pi x/a) sin(j pi y/b)`, the Airy stress
function `F` solves the compatibility equation (von Karman 1910; Marguerre/Donnell form
for a shallow shell, Chia 1980, "Nonlinear analysis of plates", ch. 1 and 6)

    (1/(E h)) lap^2 F = w_xy^2 - w_xx w_yy - kx w_yy - ky w_xx,

and loads the plate through `L(F, w) + kx F_yy + ky F_xx`, `L(F, w) = F_yy w_xx - 2
F_xy w_xy + F_xx w_yy`: the Galerkin restoring force is `R_nm = -int int (L(F, w) + kx
F_yy + ky F_xx) psi_nm dx dy` and the ROM reads `Ms theta'' + Ks theta + R(theta) = Q`.

Any plate's membrane `A = plate.membrane_stiffness()` is taken as specially orthotropic
(`A16 = A26 = 0`, warned about otherwise): with `a* = inv(A)` the compatibility operator
maps each `cos cos` and `sin sin` to itself (Lekhnitskii 1968, "Anisotropic plates",
sec. 27; Chia 1980, ch. 5), so every isotropic `E h / k^4` below is the Airy factor `g`
(`structure.airy_factor`).

Signs: `w`, `q` and the curvatures share the `+z` axis, `kx = z0_xx`, `ky = z0_yy` of
the initial rise `z0` (Donnell's strains `eps_x = u_x + w_x^2/2 - kx w`, ...; Ventsel &
Krauthammer 2001); `Nx = F_yy`, `Ny = F_xx`, `Nxy = -F_xy`, tension positive.

Stress function (the seed's particular solution `F_p`): the source `S_c = w_xy^2 - w_xx
w_yy` is a finite cosine series `sum S_pq cos(p pi x/a) cos(q pi y/b)`, `p <= 2 nx`, `q
<= 2 ny`, `S_00 = 0`, so `F_c = E h sum S_pq / k_pq^4 cos cos` (Chu & Herrmann 1956;
Chia 1980, ch. 3); the shell source `-kx w_yy - ky w_xx = sum c_ij theta_ij psi_ij`, `c_ij
= kx (j pi/b)^2 + ky (i pi/a)^2`, has the Navier solution `F_s = E h sum c_ij theta_ij /
k_ij^4 psi_ij`.

Edges: `"movable"` is `F = F_p` (no shear and no net normal force on any edge; the
edges stay straight). `"immovable"` (plates only) adds `F_g = Nx y^2/2 + Ny x^2/2` with
the forces of zero mean in-plane edge displacement, `(Nx, Ny) = [[A11, A12], [A12, A22]]
(ex, ey)`, `ex = (1/(a b)) int int w_x^2/2 = (1/8) sum theta_ij^2 (i pi/a)^2` (`ey`
alike; Chu & Herrmann 1956); its load is `(a b/4) (Nx (i pi/a)^2 + Ny (j pi/b)^2) theta`.

Potential. For a plate `R = grad U`, `U = (1/2) sum_pq n_pq g_pq S_pq^2 (+ (a b/2) (A11
ex^2 + 2 A12 ex ey + A22 ey^2) for immovable edges) >= 0`, `n_pq = int int cos^2 cos^2`.
For a shell the strong form is not a gradient (the cosine `F_c` against sine modes breaks
Betti's reciprocity by edge terms); jaxplate uses the conservative form with `U = 1/2
<F_c, S_c> + <F_s, S_c> + 1/2 <F_s, S_s>`, whose gradient

    R = -int int (L(F_c + F_s, w) + kx F_s,yy + ky F_s,xx) psi_nm
        + (E h c_nm / k_nm^4) int int S_c psi_nm

is the strong form with the shell-load coupling of `F_c` replaced by its reciprocal.
Its linear part is Navier's, `K_nm = (a b/4) E h c_nm^2 / k_nm^4` on the diagonal.
"""

import abc
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..._validation import is_concrete
from ..basis import mode_shape, sine_cosine_integral
from ..plate import AbstractPlate
from ..structure import airy_factor, shell_diagonal


def real_theta(name: str, theta) -> Array:
    """`theta` as a real array; complex amplitudes are refused (they would silently give
    a complex force), and so are concrete NaN or inf values."""
    if jnp.iscomplexobj(theta):
        raise ValueError(
            f"`{name}` must be real modal amplitudes (m), got dtype "
            f"{jnp.asarray(theta).dtype}; pass the real part if that is meant."
        )
    theta = jnp.asarray(theta)
    if is_concrete(theta) and not bool(jnp.all(jnp.isfinite(theta))):
        raise ValueError(f"`{name}` must be finite (no NaN or inf modal amplitudes).")
    return theta


def wavenumbers(plate: AbstractPlate, nx: int, ny: int) -> tuple[Array, Array]:
    """`(i pi/a, j pi/b)` for `i = 1..nx`, `j = 1..ny`."""
    i = np.arange(1, nx + 1, dtype=float)
    j = np.arange(1, ny + 1, dtype=float)
    return i * jnp.pi / plate.a, j * jnp.pi / plate.b


def cos_wavenumbers(plate: AbstractPlate, nx: int, ny: int) -> tuple[Array, Array]:
    """`(p pi/a, q pi/b)` of the cosine indices `p = 0..2 nx`, `q = 0..2 ny`."""
    p = np.arange(0, 2 * nx + 1, dtype=float)
    q = np.arange(0, 2 * ny + 1, dtype=float)
    return p * jnp.pi / plate.a, q * jnp.pi / plate.b


def airy_cos(plate: AbstractPlate, nx: int, ny: int) -> Array:
    """The Airy factor `g_pq` (`E h / k_pq^4` isotropic; `airy_factor`) on the cosine
    indices `p = 0..2 nx`, `q = 0..2 ny`, `(0,0)` entry 0."""
    px, qy = cos_wavenumbers(plate, nx, ny)
    kx2 = jnp.broadcast_to((px**2)[:, None], (2 * nx + 1, 2 * ny + 1))
    ky2 = jnp.broadcast_to((qy**2)[None, :], (2 * nx + 1, 2 * ny + 1))
    zero = np.zeros((2 * nx + 1, 2 * ny + 1), dtype=bool)
    zero[0, 0] = True
    return jnp.where(zero, 0.0, airy_factor(plate, jnp.where(zero, 1.0, kx2), ky2))


def cos_norms(plate: AbstractPlate, nx: int, ny: int) -> Array:
    """`int int cos^2(p pi x/a) cos^2(q pi y/b) dx dy`."""
    fx = np.where(np.arange(2 * nx + 1) == 0, 2.0, 1.0)
    fy = np.where(np.arange(2 * ny + 1) == 0, 2.0, 1.0)
    return plate.a * plate.b / 4.0 * (fx[:, None] * fy[None, :])


@functools.cache
def cos_sin_integrals(ns: int) -> np.ndarray:
    """`J[p, m] = int_0^pi cos(p t) sin(m t) dt`, `p = 0..2 Ns`, `m = 1..Ns`."""
    return sine_cosine_integral(np.arange(1, ns + 1)[None, :], np.arange(0, 2 * ns + 1)[:, None])


@functools.cache
def _pair_indices(ns: int) -> np.ndarray:
    """`|i-k|` and `i+k` for 1-D pairs `(i, k)`, `(2, ns, ns)`: `cos_i cos_k = (C_|i-k|
    + C_i+k)/2`, `sin_i sin_k = (C_|i-k| - C_i+k)/2`."""
    i = np.arange(1, ns + 1)
    return np.stack([np.abs(i[:, None] - i[None, :]), i[:, None] + i[None, :]])


def source_pairs(plate: AbstractPlate, nx: int, ny: int):
    """The compatibility source `S_pq = theta^T G_pq theta` in sparse form: for each
    pair `(a, b)` of flattened modes, the four cosine indices `(p, q)` it feeds and the
    values there, as four `(N, N)` arrays each of values, `p` and `q`.

    Mode `a = (i, j)` has `w_xy = u_a cos_i cos_j`, `u_a = alpha_i beta_j`, and `w_xx
    w_yy` pairs `X_a = alpha_i^2` with `Y_b = beta_l^2`; by the product rules above the
    pair's value at `(|i-k| or i+k, |j-l| or j+l)` is `u_a u_b / 4 - (X_a Y_b + Y_a
    X_b) / 8`, with `+` for the second term where exactly one of the two is a sum."""
    al, be = wavenumbers(plate, nx, ny)
    u = (al[:, None] * be[None, :]).reshape(-1)
    x = jnp.broadcast_to((al**2)[:, None], (nx, ny)).reshape(-1)
    y = jnp.broadcast_to((be**2)[None, :], (nx, ny)).reshape(-1)
    uu = 0.25 * u[:, None] * u[None, :]
    cross = 0.125 * (x[:, None] * y[None, :] + y[:, None] * x[None, :])
    idx_x, idx_y = _pair_indices(nx), _pair_indices(ny)
    four = (nx, ny, nx, ny)
    vals, pidx, qidx = [], [], []
    for s in range(2):
        for t in range(2):
            vals.append(uu - cross if s == t else uu + cross)
            pidx.append(np.broadcast_to(idx_x[s][:, None, :, None], four).reshape(nx * ny, -1))
            qidx.append(np.broadcast_to(idx_y[t][None, :, None, :], four).reshape(nx * ny, -1))
    return vals, pidx, qidx


def _mean_strains(plate: AbstractPlate, theta: Array) -> tuple[Array, Array]:
    """`ex, ey = (1/(a b)) int int w_x^2/2, w_y^2/2` (plate)."""
    al, be = wavenumbers(plate, *theta.shape)
    t2 = theta**2
    return jnp.sum(t2 * (al**2)[:, None]) / 8.0, jnp.sum(t2 * (be**2)[None, :]) / 8.0


def immovable_forces(plate: AbstractPlate, theta: Array) -> tuple[Array, Array]:
    """`(Nx, Ny) = [[A11, A12], [A12, A22]] (ex, ey)`."""
    ex, ey = _mean_strains(plate, theta)
    a = plate.membrane_stiffness()
    return a[0, 0] * ex + a[0, 1] * ey, a[0, 1] * ex + a[1, 1] * ey


def immovable_force(plate: AbstractPlate, theta: Array) -> Array:
    al, be = wavenumbers(plate, *theta.shape)
    nx, ny = immovable_forces(plate, theta)
    ab4 = plate.a * plate.b / 4.0
    return ab4 * (nx * (al**2)[:, None] + ny * (be**2)[None, :]) * theta


def immovable_potential(plate: AbstractPlate, theta: Array) -> Array:
    ex, ey = _mean_strains(plate, theta)
    a = plate.membrane_stiffness()
    c = 0.5 * plate.a * plate.b
    return c * (a[0, 0] * ex**2 + 2.0 * a[0, 1] * ex * ey + a[1, 1] * ey**2)


class AbstractVonKarmanTerms(eqx.Module):
    """The von Karman membrane terms of a Galerkin ROM, ready to evaluate.

    Built by [`jaxplate.vonkarman_terms`][]: `DenseVonKarmanTerms` (symmetrised
    tensors) or `MatrixFreeVonKarmanTerms` (exact grid transforms). For modal
    coordinates `q` (`(N,)`, index `(i-1)*ny + (j-1)`, or `(nx, ny)`; the output keeps
    the shape) the restoring force `R(q) = K q + Q(q, q) + T(q, q, q)` is the gradient of
    `U(q) = q.K.q/2 + Q q^3/3 + T q^4/4`; for a plate `K = 0`, `Q = 0` and `U >= 0`.
    `cubic`, `quadratic`, `__call__`, `potential` and `jacobian` are jitted and check
    `q` finite; `nonlinear_force` and `nonlinear_potential` are the unchecked terms the
    solvers evaluate.

    **Abstract members:** fields `plate`, `curvature` (`(kx, ky)`, 1/m), `modes`,
    `edges`, `shell` (whether shell terms are present), the class variable
    `method` (`"dense"` or `"matrix_free"`); `cubic_force`, `quadratic_force`,
    `nonlinear_potential` of real amplitudes `theta` shaped `(nx, ny)`.
    """

    plate: eqx.AbstractVar[AbstractPlate]
    curvature: eqx.AbstractVar[Float[Array, "2"]]
    modes: eqx.AbstractVar[int | tuple[int, int]]
    edges: eqx.AbstractVar[str]
    shell: eqx.AbstractVar[bool]
    method: eqx.AbstractClassVar[str]

    @abc.abstractmethod
    def cubic_force(self, theta: Float[Array, "nx ny"]) -> Float[Array, "nx ny"]:
        """`T(theta, theta, theta)`, the plate's von Karman force (unchecked)."""

    @abc.abstractmethod
    def quadratic_force(self, theta: Float[Array, "nx ny"]) -> Float[Array, "nx ny"]:
        """`Q(theta, theta)` of a shell (unchecked; only called when `shell`)."""

    @abc.abstractmethod
    def nonlinear_potential(self, theta: Float[Array, "nx ny"]) -> Float[Array, ""]:
        """`Q theta^3/3 + T theta^4/4`, the potential of `nonlinear_force` (unchecked)."""

    @property
    def mode_shape(self) -> tuple[int, int]:
        """`(nx, ny)`, streamwise x spanwise sine modes."""
        return mode_shape(self.modes)

    @property
    def linear(self) -> Float[Array, "N N"]:
        """Linear stiffness `K` `(N, N)` (Navier's shell term; zero for a plate)."""
        nx, ny = self.mode_shape
        if not self.shell:
            return jnp.zeros((nx * ny, nx * ny))
        return jnp.diag(shell_diagonal(self.plate, self.curvature, (nx, ny)).ravel())

    def nonlinear_force(self, theta) -> Array:
        """`Q(theta, theta) + T(theta, theta, theta)` for real `theta` shaped `(N,)` or
        `(nx, ny)` (same shape out), not checked finite (a NaN gives NaN)."""
        shape = jnp.shape(theta)
        theta = jnp.reshape(theta, self.mode_shape)
        r = self.cubic_force(theta)
        if self.shell:
            r = r + self.quadratic_force(theta)
        return r.reshape(shape)

    def nonlinear_jacobian(self, theta) -> Float[Array, "N N"]:
        """`d nonlinear_force / d theta` `(N, N)` at real `theta` shaped `(nx, ny)`
        (unchecked), by forward-mode autodiff (a variant may form it directly)."""
        shape = self.mode_shape
        return jax.jacfwd(lambda x: self.nonlinear_force(x.reshape(shape)).reshape(-1))(
            theta.reshape(-1))

    def _theta(self, q) -> tuple[Array, tuple[int, ...]]:
        q = real_theta("q", q)
        nx, ny = self.mode_shape
        if jnp.shape(q) not in ((nx * ny,), (nx, ny)):
            raise ValueError(
                f"`q` must have shape ({nx * ny},) or ({nx}, {ny}) for these terms, "
                f"got {q.shape}."
            )
        dtype = jnp.result_type(q.dtype, float)
        q = eqx.error_if(q, ~jnp.all(jnp.isfinite(q)),
                         "`q` (the modal amplitudes theta) must be finite (no NaN or inf).")
        return q.astype(dtype).reshape(nx, ny), q.shape

    def _force(self, theta):
        r = self.nonlinear_force(theta)
        if self.shell:
            r = r + shell_diagonal(self.plate, self.curvature, self.mode_shape) * theta
        return r

    @eqx.filter_jit
    def quadratic(self, q) -> Array:
        """Quadratic force `Q(q, q)` (zero for a plate)."""
        theta, shape = self._theta(q)
        if not self.shell:
            return jnp.zeros(shape, theta.dtype)
        return self.quadratic_force(theta).reshape(shape)

    @eqx.filter_jit
    def cubic(self, q) -> Array:
        """Cubic force `T(q, q, q)` (the plate's von Karman term)."""
        theta, shape = self._theta(q)
        return self.cubic_force(theta).reshape(shape)

    @eqx.filter_jit
    def __call__(self, q) -> Array:
        """Total restoring force `R(q)`, same shape as `q`."""
        theta, shape = self._theta(q)
        return self._force(theta).reshape(shape)

    @eqx.filter_jit
    def potential(self, q) -> Float[Array, ""]:
        """The potential `U(q)` with `grad U = R` (membrane energy for a plate)."""
        theta, _ = self._theta(q)
        u = self.nonlinear_potential(theta)
        if self.shell:
            u = u + 0.5 * jnp.sum(
                shell_diagonal(self.plate, self.curvature, self.mode_shape) * theta**2)
        return u

    @eqx.filter_jit
    def jacobian(self, q) -> Float[Array, "N N"]:
        """Exact Jacobian `dR/dq` `(N, N)` (forward-mode autodiff), symmetric."""
        theta, _ = self._theta(q)
        jac = self.nonlinear_jacobian(theta)
        if self.shell:
            jac = jac + jnp.diag(
                shell_diagonal(self.plate, self.curvature, self.mode_shape).ravel())
        return jac
