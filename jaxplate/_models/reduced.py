"""The nonlinear reduced model (the seed's eq. 17) in nondimensional form.

SI form, `theta` the modal amplitudes (m):

    M theta'' + (C + V Cv) theta' + (Ks + V^2 Kv) theta + R_nl(theta) = 0,

with the terms of `LinearModel` (`Ks` holding a shell's linear membrane stiffness) and
`R_nl` the von Karman quadratic + cubic force. It is solved in nondimensional variables

    tau = omega_11 t,    q = theta / h,    p = dq/dtau,

with `omega_11` the first dry frequency and `h` the thickness, dividing the equations by
`m_ref h omega_11^2`, `m_ref = rho_p h a b / 4` (the generalised mass of one mode). Then

    Mh q'' + Ch(V) q' + Kh(V) q + Nh(q) = 0,
    Mh = M / m_ref,  Ch = (C + V Cv) / (m_ref omega),  Kh = K(V) / (m_ref omega^2),
    Nh(q) = R_nl(h q) / (m_ref h omega^2),

(first-order form: `_models/system.py`). For the undamped seed model the energy `H =
p.Mh.p/2 + q.Kh(V).q/2 + Uh(q)`, `Uh(q) = U(h q) / (m_ref h^2 omega^2)`, is conserved.
"""

import itertools
import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _program_store
from .._physics.plate import Plate
from .._physics.structure import shell_stiffness
from .._physics.vonkarman import DenseVonKarmanTerms, VonKarmanTerms
from .._validation import is_concrete
from .linear import LinearModel, host_real
from .system import AbstractSystem


class ReducedModel(AbstractSystem):
    """A `LinearModel` plus (optionally) von Karman terms, as a nondimensional
    `AbstractSystem` (`reduced_model`, or `LinearModel.system()` for the linear one).
    Methods take and return nondimensional quantities except `to_si`/`from_si` and the
    speed `V`, in m/s.

    **Fields:** `linear` (the SI `LinearModel`), `nonlinear` (`VonKarmanTerms` or
    None for a linear ROM), `mass_inv` (`Mh^-1`), `time_scale` (`omega_11`, rad/s).
    """

    linear: LinearModel
    nonlinear: VonKarmanTerms | None
    mass_inv: Float[Array, "n n"]
    time_scale: Float[Array, ""]

    @property
    def length(self) -> Float[Array, ""]:
        """Displacement scale `h`, m."""
        return self.linear.plate.h

    @property
    def mass_scale(self) -> Float[Array, ""]:
        """`m_ref = rho_p h a b / 4`, kg: the generalised mass of one dry mode."""
        return _mass_scale(self.linear)

    # The matrices and the force are one compiled program each on the host.
    def mass(self) -> Float[Array, "n n"]:
        return _mass(self)

    def damping(self, speed) -> Float[Array, "n n"]:
        return _damping(self, host_real(speed))

    def stiffness(self, speed) -> Float[Array, "n n"]:
        return _stiffness(self, host_real(speed))

    def nonlinear_force(self, q) -> Float[Array, " n"]:
        """`Nh(q)`: quadratic + cubic von Karman force, nondimensional (`q` is not
        checked finite: the solvers report a non-finite iterate)."""
        if self.nonlinear is None:
            return jnp.zeros_like(q)
        return _nonlinear_force(self, host_real(q))

    def nonlinear_potential(self, q) -> Float[Array, ""]:
        """`Uh(q)` with `grad Uh = Nh` (the linear shell part is in `stiffness`)."""
        if self.nonlinear is None:
            return jnp.zeros(())
        theta = (self.length * q).reshape(self.nonlinear.mode_shape)
        u = self.nonlinear.nonlinear_potential(theta)
        return u / (self.mass_scale * self.length**2 * self.time_scale**2)

    def frozen_vector_field(self, speed) -> "FrozenVectorField":
        """The vector field at one speed, `Gamma(V)` formed once and (for dense von
        Karman tensors) `Mh^-1` and the scales folded into the tensors; the values of
        `vector_field`."""
        n = self.size
        gamma = self.first_order_matrix(speed)
        cubic = quadratic = cubic_slope = quadratic_slope = None
        nl = self.nonlinear
        if isinstance(nl, DenseVonKarmanTerms):
            scale = self.mass_scale * self.length * self.time_scale**2
            tensor = jnp.tensordot(self.mass_inv, nl.cubic_tensor, axes=(1, 0)) * (
                self.length**3 / scale)
            cubic = _symmetric_reduction(tensor, 3)
            cubic_slope = 3.0 * tensor.reshape(n * n, n * n)
            if nl.shell:
                tensor = jnp.tensordot(self.mass_inv, nl.quadratic_tensor, axes=(1, 0)) * (
                    self.length**2 / scale)
                quadratic = _symmetric_reduction(tensor, 2)
                quadratic_slope = 2.0 * tensor.reshape(n * n, n)
        return FrozenVectorField(gamma, cubic, quadratic, cubic_slope, quadratic_slope, self, n)

    def energy(self, z, speed) -> Float[Array, ""]:
        """`H = p.Mh.p/2 + q.Kh(V).q/2 + Uh(q)`; conserved when undamped and conservative."""
        n = self.size
        q, p = z[:n], z[n:]
        return (0.5 * p @ (self.mass() @ p) + 0.5 * q @ (self.stiffness(speed) @ q)
                + self.nonlinear_potential(q))

    def to_si(self, z) -> tuple[Array, Array]:
        """`(theta [m], theta' [m/s])` from nondimensional `z = (q, p)` (last axis)."""
        n = self.size
        return self.length * z[..., :n], self.length * self.time_scale * z[..., n:]

    def from_si(self, theta, theta_dot) -> Float[Array, "... 2n"]:
        """Nondimensional `z` from `theta` (m) and `theta'` (m/s)."""
        q = jnp.asarray(theta) / self.length
        p = jnp.asarray(theta_dot) / (self.length * self.time_scale)
        return jnp.concatenate([q, p], axis=-1)


@_program_store.stored
def _mass(model: ReducedModel):
    return model.linear.mass / model.mass_scale


@_program_store.stored
def _damping(model: ReducedModel, speed):
    return model.linear.damping_at(speed) / (model.mass_scale * model.time_scale)


@_program_store.stored
def _stiffness(model: ReducedModel, speed):
    return model.linear.stiffness_at(speed) / (model.mass_scale * model.time_scale**2)


@_program_store.stored
def _nonlinear_force(model: ReducedModel, q):
    r = model.nonlinear.nonlinear_force(model.length * q)
    return r / (model.mass_scale * model.length * model.time_scale**2)


def _mass_scale(linear: LinearModel):
    p = linear.plate
    return p.mass_per_area * 0.25 * p.a * p.b


def reduced_model(linear: LinearModel, nonlinear: VonKarmanTerms | None) -> ReducedModel:
    """Combine a `LinearModel` and its von Karman terms into a `ReducedModel`.

    The shell's linear membrane stiffness belongs to the linear model
    (`linear_model(..., curvature=...)`). Given a flat `linear` and shell terms, the
    terms' curvature is added to `linear` here (the returned model's `linear` is the
    shell's), so it is counted exactly once.

    **Raises:** `ValueError` if their mode counts differ, or if `linear` was built
    with a curvature other than the terms' (`eqx.error_if` when traced).
    """
    if not isinstance(linear, LinearModel):
        raise ValueError(f"`linear` must be a LinearModel, got {type(linear).__name__}.")
    if nonlinear is not None and nonlinear.mode_shape != linear.mode_shape:
        raise ValueError(
            f"`nonlinear` has (nx, ny) = {nonlinear.mode_shape} modes but `linear` has "
            f"{linear.mode_shape}: build both with the same `modes`."
        )
    if nonlinear is not None:
        linear = _with_curvature(linear, nonlinear)
    # one compiled program for a concrete isotropic plate's model
    compiled = isinstance(linear.plate, Plate) and is_concrete(linear)
    mass_inv, time_scale = (_compiled_scales if compiled else _scales)(linear)
    return ReducedModel(linear, nonlinear, mass_inv, time_scale)


def _scales(linear: LinearModel):
    """`(Mh^-1, time_scale)` of `linear` (the inverse symmetrised)."""
    mass_inv = jnp.linalg.inv(linear.mass / _mass_scale(linear))
    return 0.5 * (mass_inv + mass_inv.T), linear.reference_frequency


_compiled_scales = _program_store.stored(_scales, compiler_options=_program_store.QUICK_COMPILE)


def _with_curvature(linear: LinearModel, terms: VonKarmanTerms) -> LinearModel:
    """`linear` with the curvature of `terms` in its stiffness, counted once."""
    if linear.curvature is None:
        if not terms.shell:
            return linear
        stiffness = linear.stiffness + shell_stiffness(linear.plate, linear.modes,
                                                       terms.curvature)
        linear = eqx.tree_at(lambda m: m.stiffness, linear, stiffness)
        return eqx.tree_at(lambda m: m.curvature, linear, terms.curvature,
                           is_leaf=lambda x: x is None)
    message = (
        "`linear` was built with curvature {} but the von Karman terms with {}: build "
        "both with the same `curvature` (or the linear model without one)."
    )
    if is_concrete((linear.curvature, terms.curvature)):
        lk, tk = np.asarray(linear.curvature), np.asarray(terms.curvature)
        if not np.array_equal(lk, tk):
            raise ValueError(message.format(lk.tolist(), tk.tolist()))
        return linear
    differ = jnp.any(linear.curvature != terms.curvature)
    stiffness = eqx.error_if(linear.stiffness, differ, message.format("(kx, ky)", "another"))
    return eqx.tree_at(lambda m: m.stiffness, linear, stiffness)


def _symmetric_reduction(tensor, order: int):
    """`(coefficients (n, C), indices (order, C))` of a tensor symmetric in its last
    `order` indices, `T q...q = coefficients @ prod_k q[indices[k]]`: one column per
    multiset of indices, its multiplicity folded in."""
    n = tensor.shape[0]
    combos = list(itertools.combinations_with_replacement(range(n), order))
    idx = np.array(combos, dtype=np.int32).T
    mult = np.array([math.factorial(order) / np.prod([math.factorial(c)
                     for c in np.unique(t, return_counts=True)[1]]) for t in combos])
    coeffs = tensor[(slice(None),) + tuple(idx)] * jnp.asarray(mult)[None, :]
    return coeffs, jnp.asarray(idx)


class FrozenVectorField(eqx.Module):
    """`z' = Gamma z + N(z)` at a fixed speed (`ReducedModel.frozen_vector_field`), dense
    terms in symmetric-reduced form (`_symmetric_reduction`)."""

    gamma: Float[Array, "2n 2n"]
    cubic: tuple | None
    quadratic: tuple | None
    # The dense tensors' Jacobian forms (`jacobian`): `3 T` as (n^2, n^2), `2 Q` as
    # (n^2, n).
    cubic_slope: Float[Array, "n2 n2"] | None
    quadratic_slope: Float[Array, "n2 n"] | None
    model: ReducedModel
    size: int = eqx.field(static=True)

    def __call__(self, tau, z, args=None):
        del tau, args
        n = self.size
        q = z[:n]
        if self.cubic is not None:
            coeffs, idx = self.cubic
            force = coeffs @ (q[idx[0]] * q[idx[1]] * q[idx[2]])
            if self.quadratic is not None:
                coeffs, idx = self.quadratic
                force = force + coeffs @ (q[idx[0]] * q[idx[1]])
        elif self.model.nonlinear is not None:
            force = self.model.mass_inv @ self.model.nonlinear_force(q)
        else:
            force = jnp.zeros_like(q)
        return self.gamma @ z - jnp.concatenate([jnp.zeros_like(q), force])

    def jacobian(self, z) -> Float[Array, "2n 2n"]:
        """`d z' / d z`: the dense tensors' force Jacobian `3 T q q (+ 2 Q q)` (`T`
        symmetric in its last three indices) as one matrix-vector product on `q (x) q`
        (autodiff under `vmap` pays a pass over the columns per tangent, and a segment
        sum over the reduced forms a scatter per index slot), or the terms' own
        (`nonlinear_jacobian`)."""
        n = self.size
        q = z[:n]
        model = self.model
        if self.cubic is None:
            if model.nonlinear is None:
                return self.gamma
            theta = (model.length * q).reshape(model.nonlinear.mode_shape)
            dforce = model.mass_inv @ model.nonlinear.nonlinear_jacobian(theta) / (
                model.mass_scale * model.time_scale**2)
            return self.gamma.at[n:, :n].add(-dforce)
        dforce = (self.cubic_slope @ jnp.outer(q, q).reshape(-1)).reshape(n, n)
        if self.quadratic_slope is not None:
            dforce = dforce + (self.quadratic_slope @ q).reshape(n, n)
        return self.gamma.at[n:, :n].add(-dforce)
