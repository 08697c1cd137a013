"""The plate: geometry and material of a simply supported rectangular plate.

`AbstractPlate` is what every model downstream asks of a plate; `Plate` is the seed's
uniform isotropic plate (laminated and variable-thickness plates: their own modules).
"""

import abc

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._custom_types import as_real, host_math
from .._validation import (
    check_not_text,
    check_open_interval,
    check_positive,
    checked_positive,
    checked_value,
    is_concrete,
)
from .basis import mode_count, wavenumbers_squared


class AbstractPlate(eqx.Module):
    """A simply supported rectangular plate `[0, a] x [0, b]` in its sine basis.

    The interface the models need, SI units, modes `n` (`n x n`) or `(nx, ny)`,
    mode `(i, j)` at index `(i - 1) ny + (j - 1)`:

    - `a`, `b`: lengths along and across the flow, m.
    - `h`: the reference thickness, m (uniform, total laminate, or mean): the length
      scale of amplitudes (`theta / h`).
    - `mass_per_area`: the mean areal mass, kg/m^2.
    - `D`: the reference flexural rigidity, N m, of the nondimensional groups (`lambda =
      rho V^2 a^3 / D`).
    - `mass_matrix(modes)`, `stiffness_matrix(modes)`: generalised mass (kg) and bending
      stiffness (N/m) in the sine basis, by Galerkin (closed form where one exists).
    - `membrane_stiffness()`: the in-plane stiffness `A` (N/m), a 3 x 3 matrix in Voigt
      order `(xx, yy, xy)`, used by the von Karman terms and the shell's membrane
      stiffness.
    - `checked()`: the same plate with its validity enforced where values are traced
      (`eqx.error_if`).
    - `parameters()`: scalar parameters by name, for tables of values and of derivatives
      (`Design.parameters`).

    Every array field is a pytree leaf: `jax.grad` differentiates results with
    respect to all of them.
    """

    a: eqx.AbstractVar[Float[Array, ""]]
    b: eqx.AbstractVar[Float[Array, ""]]
    h: eqx.AbstractVar[Float[Array, ""]]

    @property
    @abc.abstractmethod
    def mass_per_area(self) -> Float[Array, ""]:
        """Mean areal mass, kg/m^2."""

    @property
    @abc.abstractmethod
    def D(self) -> Float[Array, ""]:
        """Reference flexural rigidity of the nondimensional groups, N m."""

    @abc.abstractmethod
    def mass_matrix(self, modes) -> Float[Array, "n n"]:
        """Generalised mass `int m psi_p psi_q dA`, kg."""

    @abc.abstractmethod
    def stiffness_matrix(self, modes) -> Float[Array, "n n"]:
        """Generalised bending stiffness (strain energy of the sine modes), N/m."""

    @abc.abstractmethod
    def membrane_stiffness(self) -> Float[Array, "3 3"]:
        """In-plane stiffness `A`, N/m, Voigt order `(xx, yy, xy)`."""

    @abc.abstractmethod
    def checked(self) -> "AbstractPlate":
        """The same plate, validity enforced for traced values."""

    @abc.abstractmethod
    def parameters(self) -> dict[str, Float[Array, ""]]:
        """Scalar parameters by name (values, or derivatives on a gradient)."""


def as_float(x):
    """`x` as a real array; a string, bool, None, dict or other non-number is kept so
    that `__check_init__` can name the field (numpy would silently parse `"0.02"` and
    take True as 1)."""
    if x is None or isinstance(x, (str, bytes, bool, np.bool_, dict)):
        return x
    try:
        return as_real(x)
    except (TypeError, ValueError):
        return x


#: The fields of `Plate` that must be positive, and their units.
_POSITIVE_FIELDS = (("a", "m"), ("b", "m"), ("h", "m"), ("E", "Pa"), ("rho", "kg/m^3"))


class Plate(AbstractPlate):
    """A simply supported rectangular plate `[0, a] x [0, b]`, SI units.

    Defaults are the seed's steel plate: `E = 2e11 Pa`, `rho = 7800 kg/m^3`, `nu =
    0.3`, `h = 0.02 m`, `a = b = 0.5 m`. Every field is an array leaf (`jax.grad`
    differentiates with respect to all of them).

    **Arguments:**

    - `a`: length along the flow (`x`), m.
    - `b`: width across the flow (`y`), m.
    - `h`: thickness, m.
    - `E`: Young's modulus, Pa.
    - `nu`: Poisson ratio, in `(-1, 0.5)`.
    - `rho`: density, kg/m^3.

    **Raises:** `ValueError` naming the argument when a value is non-finite, a length or
    modulus is not positive, or `nu` lies outside `(-1, 0.5)`.
    """

    a: Float[Array, ""] = eqx.field(default=0.5, converter=as_float)
    b: Float[Array, ""] = eqx.field(default=0.5, converter=as_float)
    h: Float[Array, ""] = eqx.field(default=0.02, converter=as_float)
    E: Float[Array, ""] = eqx.field(default=2e11, converter=as_float)
    nu: Float[Array, ""] = eqx.field(default=0.3, converter=as_float)
    rho: Float[Array, ""] = eqx.field(default=7800.0, converter=as_float)

    def __check_init__(self):
        for name in ("a", "b", "h", "E", "nu", "rho"):
            check_not_text(name, getattr(self, name))
        for name, unit in _POSITIVE_FIELDS:
            check_positive(name, getattr(self, name), unit)
        check_open_interval("nu", self.nu, -1.0, 0.5)

    def checked(self) -> "Plate":
        """The same plate, with its validity checked where values are traced: under
        `jax.jit`, `jax.grad` or `jax.vmap` the conditions of `__check_init__` are
        enforced with `eqx.error_if` (at run time, naming the field). Every model
        builder calls this."""
        if is_concrete(self):
            self.__check_init__()  # concrete (e.g. set by eqx.tree_at): check at once
            return self

        positive = {name: checked_positive(getattr(self, name),
                                           f"Plate `{name}` must be positive ({unit}).")
                    for name, unit in _POSITIVE_FIELDS}
        nu = checked_value(self.nu, (self.nu > -1.0) & (self.nu < 0.5),
                           "Plate `nu` must lie strictly between -1 and 0.5.")
        return Plate(nu=nu, **positive)

    @property
    def D(self) -> Float[Array, ""]:
        """Flexural rigidity `E h^3 / (12 (1 - nu^2))`, N m."""
        return host_math(lambda xp, e, h, nu: e * (h * h * h) / (12.0 * (1.0 - nu * nu)),
                         self.E, self.h, self.nu)

    @property
    def mass_per_area(self) -> Float[Array, ""]:
        """`rho h`, kg/m^2."""
        return host_math(lambda xp, rho, h: rho * h, self.rho, self.h)

    def mass_matrix(self, modes) -> Float[Array, "n n"]:
        """`rho h <psi_p, psi_q> = rho h (a b / 4) I`, kg."""
        return self.mass_per_area * 0.25 * self.a * self.b * jnp.eye(mode_count(modes))

    def stiffness_matrix(self, modes) -> Float[Array, "n n"]:
        """`D <lap psi_p, lap psi_q> = D k^4 (a b / 4) I`, N/m: the sine modes are the
        exact eigenmodes of the simply supported Kirchhoff plate (Leissa 1969, NASA
        SP-160, sec. 4.1)."""
        k2 = self.wavenumbers_squared(modes)
        return jnp.diag(self.D * 0.25 * self.a * self.b * k2**2)

    def membrane_stiffness(self) -> Float[Array, "3 3"]:
        """Isotropic `A = E h / (1 - nu^2) [[1, nu, 0], [nu, 1, 0], [0, 0, (1 - nu)/2]]`."""
        c = self.E * self.h / (1.0 - self.nu**2)
        nu = self.nu
        zero = jnp.zeros_like(c)
        return c * jnp.stack([
            jnp.stack([jnp.ones_like(nu), nu, zero]), jnp.stack([nu, jnp.ones_like(nu), zero]),
            jnp.stack([zero, zero, 0.5 * (1.0 - nu)]),
        ])

    def parameters(self) -> dict[str, Float[Array, ""]]:
        """`h, a, b, E, nu, rho`."""
        return {k: getattr(self, k) for k in ("h", "a", "b", "E", "nu", "rho")}

    def wavenumbers_squared(self, modes) -> Float[Array, " n"]:
        """`k_rs^2 = (r pi/a)^2 + (s pi/b)^2` for modes `(r, s)` of `modes = n` or
        `(nx, ny)`, index `(r-1)*ny + (s-1)`."""
        return wavenumbers_squared(self.a, self.b, modes)

    def dry_frequencies(self, modes) -> Float[Array, " n"]:
        """Natural frequencies in vacuo, rad/s (closed form, not sorted).

        `omega_rs = pi^2 (r^2/a^2 + s^2/b^2) sqrt(D / (rho h))`, mode `(r, s)` at
        index `(r-1)*ny + (s-1)` (`modes = n` or `(nx, ny)`).
        """
        return self.wavenumbers_squared(modes) * jnp.sqrt(self.D / self.mass_per_area)
