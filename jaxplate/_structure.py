"""Structural mass and stiffness of the plate in its sine basis (Kirchhoff plate)."""

import jax.numpy as jnp
from jaxtyping import Array, Float

from ._plate import Plate


def structural_mass(plate: Plate, modes: int) -> Float[Array, "n n"]:
    """`Ms = rho h <psi_p, psi_q> = rho h (a b / 4) I`, kg (generalised)."""
    n = modes * modes
    return plate.mass_per_area * 0.25 * plate.a * plate.b * jnp.eye(n)


def structural_stiffness(plate: Plate, modes: int) -> Float[Array, "n n"]:
    """`Ks = D <lap psi_p, lap psi_q> = D k^4 (a b / 4) I`, N/m (generalised).

    `k^2 = (r pi/a)^2 + (s pi/b)^2`: the sine modes are the exact eigenmodes of the
    simply supported Kirchhoff plate (Leissa 1969, NASA SP-160, sec. 4.1).
    """
    k2 = plate.wavenumbers_squared(modes)
    return jnp.diag(plate.D * 0.25 * plate.a * plate.b * k2**2)
