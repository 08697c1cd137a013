"""The interface every fluid model implements."""

import abc

import equinox as eqx
from jaxtyping import Array, Float

from ..plate import AbstractPlate


class FluidMatrices(eqx.Module):
    """Linear fluid load in the plate's modal coordinates, polynomial in speed `V`.

    The generalised fluid force on the plate modes is

        Q = -added_mass theta'' - V speed_damping theta' - V^2 speed_stiffness theta,

    so the linear model reads
    `(Ms + Ma) theta'' + V Cv theta' + (Ks + V^2 Kv) theta = 0`.

    **Fields:**

    - `added_mass`: `Ma` (kg).
    - `speed_damping`: `Cv` (kg/m); `V Cv` is the velocity-proportional term.
    - `speed_stiffness`: `Kv` (kg/m^2); `V^2 Kv` is the displacement term.
    - `conservative`: True when `Ma` is symmetric, `Cv` skew and `Kv` symmetric
      (a gyroscopic conservative system, DESIGN.md section 3).
    """

    added_mass: Float[Array, "n n"]
    speed_damping: Float[Array, "n n"]
    speed_stiffness: Float[Array, "n n"]
    conservative: bool = eqx.field(static=True, default=False)

    @property
    def gyroscopic(self) -> Float[Array, "n n"]:
        """`G`, the skew matrix of `V G theta'` (equal to `speed_damping`)."""
        return self.speed_damping

    @property
    def flow_stiffness(self) -> Float[Array, "n n"]:
        """`Kf` of `-V^2 Kf theta` (equal to `-speed_stiffness`)."""
        return -self.speed_stiffness


class AbstractFluid(eqx.Module):
    """A fluid model: turns a plate and its mode count into `FluidMatrices`."""

    @abc.abstractmethod
    def matrices(self, plate: AbstractPlate, modes) -> FluidMatrices:
        """The linear fluid matrices for `modes x modes` plate modes (`modes = n`) or
        `nx x ny` (`modes = (nx, ny)`, basis order of `_physics/basis.py`)."""

    @abc.abstractmethod
    def checked(self) -> "AbstractFluid":
        """The same fluid, its validity enforced where values are traced
        (`eqx.error_if`, as `AbstractPlate.checked`); `linear_model` calls this."""

    @property
    @abc.abstractmethod
    def density(self) -> Float[Array, ""]:
        """Fluid density, kg/m^3."""

    @abc.abstractmethod
    def dynamic_pressure_parameter(self, plate: AbstractPlate, speed) -> Float[Array, "..."]:
        """The nondimensional dynamic pressure `lambda` at flow speed `speed` (m/s)."""
