"""First-order supersonic piston theory (quasi-steady, linear), flow along `x`.

The gas flows with speed `U` and Mach number `M > 1` over the `+z` face of the
plate (one-sided, as for a skin panel over a closed cavity). The pressure on that
face, relative to the free stream, is (Ashley & Zartarian 1956, J. Aeronaut. Sci.
23(12); Dowell, *Aeroelasticity of Plates and Shells*, 1975, ch. 2-3)

    p - p_inf = (2 q_d / beta) (w_x + ((M^2 - 2) / (M^2 - 1)) w_t / U),

`q_d = rho U^2 / 2`, `beta = sqrt(M^2 - 1)`, so the net load on the plate in `+z`
is `q = -(p - p_inf)`. A face that tilts into the flow (`w_x > 0`) is compressed
and pushed back; the `w_t` term is aerodynamic damping (positive for `M > sqrt 2`).
"""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..._custom_types import as_real, host_math
from ..._validation import (
    check_finite,
    check_nonnegative,
    check_not_text,
    check_positive,
    checked_positive,
    checked_value,
    is_concrete,
)
from ..basis import canonical_modes, derivative_forms, mode_count, overlap_forms
from ..plate import AbstractPlate, as_float
from .base import AbstractFluid, FluidMatrices


def _beta(xp, mach):
    return xp.sqrt(mach * mach - 1.0)


def _damping_factor(xp, mach):
    return (mach * mach - 2.0) / (mach * mach - 1.0)


class PistonTheory(AbstractFluid):
    """First-order piston theory for a supersonic gas flowing along `x`.

    With the speed parameter `V = U` (m/s) of `FluidMatrices`, projecting
    `q = -(rho U^2 / beta) w_x - (rho U / beta) ((M^2 - 2)/(M^2 - 1)) w_t` on the
    sine modes `psi_s` gives

    - `speed_stiffness Kv = (rho / beta) <psi_s, d/dx psi_r>`, skew-symmetric
      (integration by parts; the modes vanish on the edges): `V^2 Kv` is the aerodynamic
      stiffness, a non-conservative (circulatory) force;
    - `speed_damping Cv = (rho / beta) ((M^2 - 2)/(M^2 - 1)) <psi_s, psi_r>`, symmetric,
      positive definite for `M > sqrt 2` (zero when `aerodynamic_damping=False`);
    - `added_mass = 0` (piston theory is quasi-steady).

    The model is not conservative and has no static divergence (`Kv` is skew); the
    panel loses stability by coupled-mode flutter (no aerodynamic damping) or, a
    little later, at a generic Hopf point. Critical `lambda = rho U^2 a^3 / (beta
    D)`: 343.3 for a 2-D panel and 512.6 for a square plate (Dowell 1975, undamped;
    this basis converges to 343.36 and 512.65). Modes of different spanwise index do
    not couple (`d/dx` keeps the `y` factor), so each spanwise index is its own
    chordwise problem; index 1 is the critical one.

    `M` and `U` are independent parameters, as in Dowell's `lambda`, mass ratio and
    `M` (the speed of sound would tie them: `U = M c`). Piston theory is accurate
    for roughly `M > 1.6`; for `1 < M < sqrt 2` the damping coefficient is negative
    (the formula's own limit, kept as is).

    **Arguments:**

    - `mach`: Mach number `M`, must exceed 1.
    - `rho`: gas density, kg/m^3 (default 1.225, sea-level air).
    - `aerodynamic_damping`: keep the `w_t` term (default True). False gives the
      classical undamped problem of the published `lambda_cr`.
    - `one_sided`: flow on the `+z` face only (default True, Dowell's panel). False
      puts the same flow on both faces: the load doubles, so the model equals the
      one-sided one with `2 rho`; `lambda` and `mass_ratio` stay per face.

    **Raises:** `ValueError` naming the argument for a non-finite or non-scalar
    `mach`/`rho`, `mach <= 1`, `rho <= 0`, or non-bool flags.
    """

    mach: Float[Array, ""] = eqx.field(converter=as_float)
    rho: Float[Array, ""] = eqx.field(default=1.225, converter=as_float)
    aerodynamic_damping: bool = eqx.field(default=True, static=True)
    one_sided: bool = eqx.field(default=True, static=True)

    def __check_init__(self):
        for name in ("mach", "rho"):
            check_not_text(name, getattr(self, name))
            if jnp.ndim(getattr(self, name)) != 0:
                raise ValueError(
                    f"`{name}` must be a scalar, got shape {jnp.shape(getattr(self, name))}; "
                    "use jax.vmap over PistonTheory for a parameter sweep."
                )
        check_finite("mach", self.mach)
        if is_concrete(self.mach) and not float(self.mach) > 1.0:
            raise ValueError(
                f"`mach` must exceed 1 (piston theory is supersonic), got {float(self.mach)}. "
                "For subsonic or incompressible flow use jaxplate.PotentialFlow."
            )
        check_positive("rho", self.rho, "kg/m^3")
        for name in ("aerodynamic_damping", "one_sided"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"`{name}` must be True or False, got {getattr(self, name)!r}.")

    def checked(self) -> "PistonTheory":
        if is_concrete((self.mach, self.rho)):
            self.__check_init__()  # concrete (e.g. set by eqx.tree_at): check at once
            return self
        mach = as_real(self.mach)
        return eqx.tree_at(lambda f: (f.mach, f.rho), self, (
            checked_value(mach, jnp.isfinite(mach) & (mach > 1.0),
                          "PistonTheory `mach` must be finite and exceed 1."),
            checked_positive(self.rho, "PistonTheory `rho` (gas density) must be finite "
                             "and positive (kg/m^3)."),
        ))

    @property
    def density(self) -> Float[Array, ""]:
        return self.rho

    @property
    def beta(self) -> Float[Array, ""]:
        """`sqrt(M^2 - 1)`."""
        return host_math(_beta, self.mach)

    @property
    def damping_factor(self) -> Float[Array, ""]:
        """`(M^2 - 2) / (M^2 - 1)`, the factor of the `w_t / U` term."""
        return host_math(_damping_factor, self.mach)

    def dynamic_pressure_parameter(self, plate: AbstractPlate, speed) -> Float[Array, "..."]:
        """`lambda = 2 q_d a^3 / (beta D) = rho U^2 a^3 / (beta D)` (Dowell 1975).

        Per face: with `one_sided=False` the load is `2 lambda`.
        """
        return host_math(lambda xp, rho, u, a, beta, d: rho * xp.asarray(u) ** 2 * (a * a * a)
                         / (beta * d), self.rho, speed, plate.a, self.beta, plate.D)

    def speed_for_lambda(self, plate: AbstractPlate, lam) -> Float[Array, "..."]:
        """The flow speed `U = sqrt(lambda beta D / (rho a^3))` (m/s) of a given `lambda`.

        **Raises:** `ValueError` for a negative or non-finite `lam`.
        """
        check_nonnegative("lam", lam)
        return host_math(lambda xp, lam, beta, d, rho, a: xp.sqrt(
            lam * beta * d / (rho * (a * a * a))), as_real(lam), self.beta, plate.D, self.rho,
            plate.a)

    def mass_ratio(self, plate: AbstractPlate) -> Float[Array, ""]:
        """`mu = rho a / (rho_p h)` (Dowell 1975); the nondimensional damping is
        `((M^2 - 2)/(M^2 - 1)) sqrt(lambda mu / beta)` in time scaled by
        `sqrt(rho_p h a^4 / D)`."""
        return host_math(lambda xp, rho, a, m: rho * a / m, self.rho, plate.a,
                         plate.mass_per_area)

    def matrices(self, plate: AbstractPlate, modes) -> FluidMatrices:
        """`Kv` (skew), `Cv` (symmetric) and zero added mass; see the class docstring.

        `<psi_s, d/dx psi_r>` is `derivative_matrix`, `<psi_s, psi_r>` is
        `overlap_matrix` (closed forms, `_physics/basis.py`). `modes` is `n` or
        `(nx, ny)`: panel flutter needs many streamwise and few spanwise modes.
        """
        modes = canonical_modes(modes)
        n = mode_count(modes)
        sides = 1.0 if self.one_sided else 2.0

        def forms(xp, rho, mach, a, b):
            scale = sides * rho / _beta(xp, mach)
            damping = (scale * _damping_factor(xp, mach) * overlap_forms(xp, a, b, modes, modes)
                       if self.aerodynamic_damping else xp.zeros((n, n)))
            return xp.zeros((n, n)), damping, scale * derivative_forms(xp, b, modes, modes)

        added_mass, damping, stiffness = host_math(forms, self.rho, self.mach, plate.a, plate.b)
        return FluidMatrices(
            added_mass=added_mass, speed_damping=damping, speed_stiffness=stiffness,
            conservative=False,
        )
