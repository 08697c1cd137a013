"""Structural mass and stiffness of the plate in its sine basis (Kirchhoff plate).

`modes` is an int `n` (`n x n` sine modes) or a pair `(nx, ny)` (streamwise x
spanwise), mode `(i, j)` at index `(i - 1) ny + (j - 1)` (`_physics/basis.py`).
"""

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._custom_types import as_real
from .._validation import check_finite, check_nonnegative
from .basis import mode_count, mode_shape, wavenumbers_squared
from .plate import Plate


def dry_frequencies(plate: Plate, modes) -> Float[Array, " n"]:
    """In-vacuo frequencies of the `nx x ny` sine modes, rad/s, in the basis order.

    `omega_ij = pi^2 (i^2/a^2 + j^2/b^2) sqrt(D / (rho h))` (Leissa 1969, NASA
    SP-160, sec. 4.1); `Plate.dry_frequencies` for a square set.
    """
    return wavenumbers_squared(plate.a, plate.b, modes) * jnp.sqrt(plate.D / plate.mass_per_area)


def structural_mass(plate: Plate, modes) -> Float[Array, "n n"]:
    """`Ms = rho h <psi_p, psi_q> = rho h (a b / 4) I`, kg (generalised)."""
    n = mode_count(modes)
    return plate.mass_per_area * 0.25 * plate.a * plate.b * jnp.eye(n)


def structural_stiffness(plate: Plate, modes) -> Float[Array, "n n"]:
    """`Ks = D <lap psi_p, lap psi_q> = D k^4 (a b / 4) I`, N/m (generalised).

    `k^2 = (r pi/a)^2 + (s pi/b)^2`: the sine modes are the exact eigenmodes of the
    simply supported Kirchhoff plate (Leissa 1969, NASA SP-160, sec. 4.1).
    """
    k2 = wavenumbers_squared(plate.a, plate.b, modes)
    return jnp.diag(plate.D * 0.25 * plate.a * plate.b * k2**2)


def structural_damping(plate: Plate, modes, ratios) -> Float[Array, "n n"]:
    """Modal structural damping `C = diag(2 zeta_rs omega_rs Ms)` on the dry modes.

    The sine modes are the plate's in-vacuo modes, so a damping ratio per dry mode
    is diagonal in them (ratios of the structure, not of the wet system).

    **Arguments:** `ratios`, a scalar or an array of shape `(nx*ny,)` in the
    basis order, each `>= 0`.

    **Raises:** `ValueError` naming `damping_ratios` for a negative ratio or an
    array that is neither a scalar nor of length `nx*ny`.
    """
    check_nonnegative("damping_ratios", ratios)
    zeta = as_real(ratios)
    nx, ny = mode_shape(modes)
    n = nx * ny
    if zeta.shape not in ((), (n,)):
        raise ValueError(
            f"`damping_ratios` must be a scalar or hold one ratio per plate mode, "
            f"shape ({n},) for modes={modes} (basis order (i-1)*{ny} + (j-1)), got "
            f"shape {zeta.shape}."
        )
    zeta = jnp.broadcast_to(zeta, (n,))
    ms = plate.mass_per_area * 0.25 * plate.a * plate.b
    return jnp.diag(2.0 * zeta * dry_frequencies(plate, modes) * ms)


def rayleigh_damping(plate: Plate, modes, mass_coeff, stiffness_coeff):
    """Rayleigh damping `C = c_m Ms + c_k Ks` (`c_m` in 1/s, `c_k` in s, both >= 0).

    Modal ratio of dry mode `r`: `zeta_r = c_m / (2 omega_r) + c_k omega_r / 2`.
    """
    check_nonnegative("rayleigh mass coefficient", mass_coeff, "1/s")
    check_nonnegative("rayleigh stiffness coefficient", stiffness_coeff, "s")
    return mass_coeff * structural_mass(plate, modes) + stiffness_coeff * structural_stiffness(
        plate, modes
    )


def geometric_stiffness(plate: Plate, modes, nx, ny) -> Float[Array, "n n"]:
    """Stiffness of uniform in-plane forces `Nx`, `Ny` (N/m, tension positive).

    The load `Nx w_xx + Ny w_yy` projected on the modes gives
    `Kg = (a b / 4) diag(Nx (r pi/a)^2 + Ny (s pi/b)^2)`: tension stiffens,
    compression softens, and `Ks + Kg` loses definiteness at static buckling
    (Timoshenko & Gere 1961, sec. 9.2). In nondimensional form `Rx = Nx a^2 / D`.
    """
    check_finite("Nx", nx)
    check_finite("Ny", ny)
    mx, my = mode_shape(modes)
    kx2 = ((np.arange(1, mx + 1) * jnp.pi / plate.a) ** 2)[:, None] * jnp.ones((1, my))
    ky2 = jnp.ones((mx, 1)) * ((np.arange(1, my + 1) * jnp.pi / plate.b) ** 2)[None, :]
    diag = (nx * kx2 + ny * ky2).reshape(-1)
    return jnp.diag(0.25 * plate.a * plate.b * diag)


def shell_stiffness(plate: Plate, modes, curvature) -> Float[Array, "n n"]:
    """Linear membrane stiffness of a shallow shell with curvatures `(kx, ky)` (1/m).

    The linear part of the Marguerre/Donnell compatibility source,
    `-kx w_yy - ky w_xx = sum c_rs theta_rs psi_rs` with
    `c_rs = kx (s pi/b)^2 + ky (r pi/a)^2`, has the Navier solution
    `F = E h sum c_rs theta_rs / k_rs^4 psi_rs`, whose load `kx F_yy + ky F_xx`
    gives `Kc = (a b / 4) diag(E h c_rs^2 / k_rs^4)`, N/m (Leissa 1973, NASA
    SP-288, shallow shells with shear-diaphragm edges; the linear term of
    `jaxplate.VonKarmanTerms`, see `_physics/vonkarman.py`). Zero for a flat plate.
    """
    k = as_real(curvature)
    mx, my = mode_shape(modes)
    ax2 = ((np.arange(1, mx + 1) * jnp.pi / plate.a) ** 2)[:, None] * jnp.ones((1, my))
    by2 = jnp.ones((mx, 1)) * ((np.arange(1, my + 1) * jnp.pi / plate.b) ** 2)[None, :]
    c = k[0] * by2 + k[1] * ax2
    diag = (plate.E * plate.h * c**2 / (ax2 + by2) ** 2).reshape(-1)
    return jnp.diag(0.25 * plate.a * plate.b * diag)
