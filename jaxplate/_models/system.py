"""The one dynamical-system abstraction under every analysis.

A jaxplate system is `Mh q'' + Ch(V) q' + Kh(V) q + Nh(q) = 0`, nondimensional, in time
`tau = time_scale * t` (`time_scale` in rad/s), with the flow speed `V` (m/s) as its
parameter. Its first-order form `z' = Gamma(V) z + N(z)`, `z = (q, p)`, `p = dq/dtau`,

    Gamma(V) = [[0, I], [-Mh^-1 Kh(V), -Mh^-1 Ch(V)]],   N(z) = (0, -Mh^-1 Nh(q)),

its Jacobian and spectrum (in 1/s) are built here once; every analysis stands on these.
"""

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Complex, Float

from .._custom_types import as_real


class AbstractSystem(eqx.Module):
    """`Mh q'' + Ch(V) q' + Kh(V) q + Nh(q) = 0` (module docstring).

    **Abstract members:** `mass()`, `damping(speed)`, `stiffness(speed)`,
    `nonlinear_force(q)`; fields `mass_inv` (`Mh^-1`, symmetric) and `time_scale`
    (rad/s).
    """

    mass_inv: eqx.AbstractVar[Float[Array, "n n"]]
    time_scale: eqx.AbstractVar[Float[Array, ""]]

    @abc.abstractmethod
    def mass(self) -> Float[Array, "n n"]:
        """`Mh`."""

    @abc.abstractmethod
    def damping(self, speed) -> Float[Array, "n n"]:
        """`Ch(V)`."""

    @abc.abstractmethod
    def stiffness(self, speed) -> Float[Array, "n n"]:
        """`Kh(V)`."""

    @abc.abstractmethod
    def nonlinear_force(self, q) -> Float[Array, " n"]:
        """`Nh(q)` (zero for a linear system)."""

    @property
    def size(self) -> int:
        """Number of modal coordinates `n` (the state has `2n`)."""
        return self.mass_inv.shape[0]

    def static_residual(self, q, speed) -> Float[Array, " n"]:
        """`Kh(V) q + Nh(q)`: zero at a static equilibrium."""
        return self.stiffness(speed) @ q + self.nonlinear_force(q)

    def first_order_matrix(self, speed) -> Float[Array, "2n 2n"]:
        """`Gamma(V)`, the linear part of `vector_field`."""
        n = self.size
        top = jnp.concatenate([jnp.zeros((n, n)), jnp.eye(n)], axis=1)
        bottom = jnp.concatenate(
            [-self.mass_inv @ self.stiffness(speed), -self.mass_inv @ self.damping(speed)], axis=1)
        return jnp.concatenate([top, bottom], axis=0)

    def vector_field(self, tau, z, speed) -> Float[Array, " 2n"]:
        """`z' = Gamma(V) z + N(z)`; signature `(t, y, args)` for diffrax."""
        del tau
        n = self.size
        q, p = z[:n], z[n:]
        force = self.damping(speed) @ p + self.static_residual(q, speed)
        return jnp.concatenate([p, -self.mass_inv @ force])

    def jacobian(self, z, speed) -> Float[Array, "2n 2n"]:
        """Exact Jacobian of `vector_field` at `z` (forward-mode autodiff)."""
        return jax.jacfwd(lambda y: self.vector_field(0.0, y, speed))(z)

    def linearisation(self, speed, state=None) -> Float[Array, "2n 2n"]:
        """`Gamma(V)` about the flat state, or the Jacobian about `state` (a `2n` state)."""
        if state is None:
            return self.first_order_matrix(speed)
        return self.jacobian(state, speed)

    def eigenvalues(self, speed, state=None) -> Complex[Array, " 2n"]:
        """Eigenvalues (1/s) of the linearisation, `z ~ exp(lambda t)`, solved in the
        nondimensional time (which balances the matrix). Not differentiable (LAPACK
        `geev`): critical speeds have their own defining systems. `speed` is checked
        finite at run time (`eqx.error_if`). One compiled program."""
        return _spectrum(self, as_real(speed), state, False)

    def eigenpairs(self, speed, state=None
                   ) -> tuple[Complex[Array, " 2n"], Complex[Array, "2n 2n"]]:
        """Eigenvalues (1/s) and eigenvectors (columns, nondimensional state `z`);
        `speed` checked as in `eigenvalues`."""
        return _spectrum(self, as_real(speed), state, True)


@eqx.filter_jit
def _spectrum(system: AbstractSystem, speed, state, vectors: bool):
    """`AbstractSystem.eigenvalues`, or with `vectors` `eigenpairs`."""
    speed = eqx.error_if(jnp.asarray(speed), ~jnp.isfinite(speed),
                         "the flow speed must be finite (got NaN or inf), m/s.")
    matrix = jax.lax.stop_gradient(system.linearisation(speed, state))
    if not vectors:
        return system.time_scale * jnp.linalg.eigvals(matrix)
    lam, vec = jnp.linalg.eig(matrix)
    return system.time_scale * lam, vec
