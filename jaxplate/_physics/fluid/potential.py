"""Incompressible potential flow on both sides of the plate (the seed model).

The plate carries a potential jump `gamma = phi_+ - phi_-`; kinematics on both sides
`dphi/dz = V w_x + w_t`, a double-layer potential with the hypersingular integral
equation `V w_x + w_t = (1/4 pi) f.p. int_S gamma / r^3 dS`, and the linearised
Bernoulli load `q = p_- - p_+ = rho_w (gamma_t + V gamma_x)` (DESIGN.md section 1).
"""

import equinox as eqx
import jax.numpy as jnp
import jax.scipy.linalg as jsl
from jaxtyping import Array, Float

from ... import _compile
from ..._validation import (
    check_mode_count,
    check_not_text,
    check_positive,
    checked_positive,
    is_concrete,
)
from ..basis import canonical_modes
from ..circulation.base import AbstractCirculationBasis
from ..circulation.sine import SineBasis
from ..plate import AbstractPlate, as_float
from .base import AbstractFluid, FluidMatrices


class PotentialFlow(AbstractFluid):
    """Two-sided incompressible, inviscid, irrotational flow along `x` (the seed).

    **Arguments:**

    - `rho`: fluid density, kg/m^3 (default water, 1000).
    - `circulation_modes`: `N1`, circulation modes per direction (`N1 x N1` modes for
      `gamma`). The fluid converges more slowly than the plate: use `N1 >= 2 Ns`.
    - `basis`: the circulation basis (default `SineBasis()`, the seed's).
    - `sound_speed`: m/s, only to label speeds by a Mach number (default 1480, water);
      the model itself is incompressible.

    **Raises:** `ValueError` for a `rho` or `sound_speed` that is not a finite
    positive number (a bool or text included), `modes < 1`; under a transform
    (`checked`) the same at run time.
    """

    rho: Float[Array, ""] = eqx.field(default=1000.0, converter=as_float)
    circulation_modes: int = eqx.field(default=12, static=True)
    sound_speed: Float[Array, ""] = eqx.field(default=1480.0, converter=as_float)
    basis: AbstractCirculationBasis = SineBasis()

    def __check_init__(self):
        check_not_text("rho", self.rho)
        check_not_text("sound_speed", self.sound_speed)
        check_positive("rho", self.rho, "kg/m^3")
        check_mode_count("circulation_modes", self.circulation_modes)
        if not isinstance(self.basis, AbstractCirculationBasis):
            raise ValueError(
                "`basis` must be a circulation basis such as jaxplate.SineBasis(), got "
                f"{type(self.basis).__name__}."
            )
        check_positive("sound_speed", self.sound_speed, "m/s")

    def checked(self) -> "PotentialFlow":
        if is_concrete((self.rho, self.sound_speed)):
            self.__check_init__()  # concrete (e.g. set by eqx.tree_at): check at once
            return self
        return eqx.tree_at(lambda f: (f.rho, f.sound_speed), self, (
            checked_positive(self.rho, "PotentialFlow `rho` (fluid density) must be "
                             "finite and positive (kg/m^3)."),
            checked_positive(self.sound_speed, "PotentialFlow `sound_speed` must be "
                             "finite and positive (m/s)."),
        ))

    @property
    def density(self) -> Float[Array, ""]:
        return self.rho

    def dynamic_pressure_parameter(self, plate: AbstractPlate, speed) -> Float[Array, "..."]:
        """`lambda = rho_w V^2 a^3 / D`."""
        return self.rho * jnp.asarray(speed) ** 2 * plate.a**3 / plate.D

    def matrices(self, plate: AbstractPlate, modes) -> FluidMatrices:
        """Added mass `Ma = -rho P^T A^-1 P` (SPD), gyroscopic `G = -rho (P^T A^-1 B - B^T
        A^-1 P)` (skew) and flow stiffness `Kf = -rho B^T A^-1 B` (PSD) from eliminating
        the circulation (DESIGN.md section 3). `modes` is `n` or `(nx, ny)` plate modes;
        the circulation basis stays `N1 x N1`."""
        modes = canonical_modes(modes)
        # the projected kinematics A C = P theta' + V B theta
        a_mat, p_mat, b_mat = self.basis.galerkin_matrices(plate.a, plate.b,
                                                           self.circulation_modes, modes)
        added_mass, gyroscopic, speed_stiffness = _eliminate(self.rho, a_mat, p_mat, b_mat)
        return FluidMatrices(
            added_mass=added_mass, speed_damping=gyroscopic, speed_stiffness=speed_stiffness,
            conservative=True,
        )


@_compile.jit(compiler_options=_compile.QUICK_COMPILE)
def _eliminate(rho, a_mat, p_mat, b_mat):
    """`(Ma, G, Kv = -Kf)` from the Galerkin matrices (`PotentialFlow.matrices`)."""
    # -A is symmetric positive definite.
    factor = jsl.cho_factor(-a_mat)
    ainv_p = -jsl.cho_solve(factor, p_mat)
    ainv_b = -jsl.cho_solve(factor, b_mat)
    added_mass = -rho * p_mat.T @ ainv_p
    coupling = p_mat.T @ ainv_b
    gyroscopic = -rho * (coupling - coupling.T)
    flow_stiffness = -rho * b_mat.T @ ainv_b
    # Symmetrise what is symmetric in exact arithmetic.
    return (0.5 * (added_mass + added_mass.T), gyroscopic,
            -0.5 * (flow_stiffness + flow_stiffness.T))

