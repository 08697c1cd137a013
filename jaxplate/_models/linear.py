"""The linear reduced model `M theta'' + (C + V Cv) theta' + (Ks + V^2 Kv) theta = 0`."""

import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Complex, Float

from .. import _program_store
from .._custom_types import as_real, to_device
from .._physics.basis import canonical_modes, mode_count, mode_label, mode_shape
from .._physics.fluid.base import AbstractFluid
from .._physics.plate import AbstractPlate, Plate
from .._physics.structure import (
    dry_frequencies,
    geometric_stiffness,
    rayleigh_damping,
    shell_stiffness,
    structural_damping,
    structural_mass,
    structural_stiffness,
    symmetric_generalized_eigh,
)
from .._validation import checked_input, is_concrete, real_pair


class LinearModel(eqx.Module):
    """The linear model of the plate in its fluid, in SI modal coordinates.

    `M theta'' + (C + V Cv) theta' + (Ks + V^2 Kv) theta = 0` with `M = Ms + Ma`; for the
    seed's potential flow `Cv = G` is skew and `Kv = -Kf` (gyroscopic, conservative).
    Build it with `linear_model(plate, fluid, modes)`.

    **Fields:** `mass`, `damping` (structural), `stiffness` (`Ks`, with in-plane loads
    and a shell's membrane stiffness), `speed_damping` (`Cv`), `speed_stiffness` (`Kv`),
    `plate`, `fluid` (None in vacuo), `modes` (`Ns` for a square set, else `(nx, ny)`;
    `mode_shape` is always the pair, mode `(i, j)` at `(i - 1) ny + (j - 1)`),
    `conservative`, `curvature` (`(kx, ky)`, 1/m, or None for a flat plate).
    """

    mass: Float[Array, "n n"]
    damping: Float[Array, "n n"]
    stiffness: Float[Array, "n n"]
    speed_damping: Float[Array, "n n"]
    speed_stiffness: Float[Array, "n n"]
    plate: AbstractPlate
    fluid: AbstractFluid | None
    modes: int | tuple[int, int] = eqx.field(static=True)
    conservative: bool = eqx.field(static=True)
    curvature: Float[Array, "2"] | None = None

    @property
    def mode_shape(self) -> tuple[int, int]:
        """`(nx, ny)`: streamwise x spanwise sine modes (`(Ns, Ns)` for a square set)."""
        return mode_shape(self.modes)

    @property
    def size(self) -> int:
        """Number of plate modes `nx ny`."""
        nx, ny = self.mode_shape
        return nx * ny

    @property
    def reference_frequency(self) -> Float[Array, ""]:
        """`omega_11 = sqrt(K_11 / M_11)` of the plate's mode (1, 1) alone (rad/s), the
        time scale of the eigen solves."""
        if _compilable(self.plate):
            return _compiled_reference_frequency(self.plate)
        return dry_frequencies(self.plate, 1)[0]

    def damping_at(self, speed) -> Float[Array, "n n"]:
        """`C + V Cv`."""
        return self.damping + speed * self.speed_damping

    def stiffness_at(self, speed) -> Float[Array, "n n"]:
        """`Ks + V^2 Kv`."""
        return self.stiffness + speed**2 * self.speed_stiffness

    def system(self):
        """This model as a nondimensional `AbstractSystem` (a `ReducedModel` without von
        Karman terms), on which every eigenvalue sweep and defining system works."""
        from .reduced import reduced_model

        return reduced_model(self, None)

    def eigenvalues(self, speed) -> Complex[Array, " 2n"]:
        """Eigenvalues `lambda` (1/s) at `speed`, `theta ~ exp(lambda t)`; not
        differentiable."""
        return self.system().eigenvalues(speed)

    @property
    def damped(self) -> bool:
        """Whether the model dissipates: structural damping, or a non-conservative speed
        damping (a conservative `Cv` is gyroscopic). A concrete model only."""
        return bool(np.asarray(self.damping).any()) or (
            not self.conservative and bool(np.asarray(self.speed_damping).any()))

    def natural_frequencies(self) -> Float[Array, " n"]:
        """Undamped natural frequencies at rest (rad/s, ascending): `Ks x = w^2 M x`."""
        return _natural_frequencies(self.stiffness, self.mass)

    def dry_frequencies(self) -> Float[Array, " n"]:
        """In-vacuo frequencies of the same modes (rad/s, ascending; `dry_frequencies`)."""
        if _compilable(self.plate):
            return _compiled_sorted_dry_frequencies(self.plate, self.modes)
        return _sorted_dry_frequencies(self.plate, self.modes)

    def divergence_modes(self) -> tuple[Float[Array, " k"], Float[Array, "n k"]]:
        """Divergence speeds (m/s, ascending) and their mode shapes (columns).

        `Ks x = V^2 Kf x` (`Kf = -Kv`) as `Kf x = mu Ks x`, `mu = 1/V^2`; modes with `mu
        <= 0` come out as `inf`. Shapes are `Ks`-orthonormal. Differentiable for
        distinct speeds; damping does not enter.
        """
        if not self.conservative:
            raise ValueError(
                "divergence speeds from the symmetric problem need a conservative model; "
                "for this fluid use stability_map (or jaxplate.critical_points)."
            )
        return _divergence_modes(self.speed_stiffness, self.stiffness)

    def divergence_speeds(self) -> Float[Array, " k"]:
        """All divergence speeds (m/s, ascending; `divergence_modes`), differentiable."""
        return self.divergence_modes()[0]

    def dynamic_pressure_parameter(self, speed) -> Float[Array, "..."]:
        """The fluid's nondimensional dynamic pressure `lambda` at `speed`: `rho_w V^2 a^3 /
        D` for two-sided potential flow, zero in vacuo."""
        if self.fluid is None:
            return jnp.zeros_like(as_real(speed))
        if _compilable(self.plate) and is_concrete((self.fluid, speed)):
            return _compiled_dynamic_pressure(self.fluid, self.plate, host_real(speed))
        return self.fluid.dynamic_pressure_parameter(self.plate, speed)

    def mass_ratio(self) -> Float[Array, ""]:
        """`rho_w a / (rho_p h)`."""
        if self.fluid is None:
            return jnp.zeros(())
        if _compilable(self.plate) and is_concrete(self.fluid):
            return _compiled_mass_ratio(self.fluid, self.plate)
        return _mass_ratio(self.fluid, self.plate)


def _compilable(plate) -> bool:
    """True for a concrete isotropic `Plate`, whose closed forms run as one program."""
    return isinstance(plate, Plate) and is_concrete(plate)


def host_real(x):
    """`x` with a Python number or a list/tuple as a NumPy array (traced by
    `eqx.filter_jit`, not compiled in); arrays and tracers as they are."""
    if isinstance(x, (bool, int, float)):
        return np.asarray(x, dtype=jax.dtypes.canonicalize_dtype(float))
    if isinstance(x, (list, tuple)):
        return np.asarray(x)
    return x


@_program_store.stored(compiler_options=_program_store.QUICK_COMPILE)
def _compiled_reference_frequency(plate):
    return dry_frequencies(plate, 1)[0]


def _sorted_dry_frequencies(plate, modes):
    return jnp.sort(dry_frequencies(plate, modes))


_compiled_sorted_dry_frequencies = _program_store.stored(_sorted_dry_frequencies)


@_program_store.stored
def _compiled_dynamic_pressure(fluid, plate, speed):
    return fluid.dynamic_pressure_parameter(plate, speed)


def _mass_ratio(fluid, plate):
    return fluid.density * plate.a / plate.mass_per_area


_compiled_mass_ratio = _program_store.stored(_mass_ratio)


@_program_store.stored
def _natural_frequencies(stiffness, mass):
    """`sqrt(mu)` of `Ks x = mu M x`, ascending."""
    mu, _ = symmetric_generalized_eigh(stiffness, mass)
    return jnp.sqrt(mu)


@_program_store.stored(compiler_options=_program_store.QUICK_COMPILE)
def _divergence_modes(speed_stiffness, stiffness):
    """`LinearModel.divergence_modes` from `Kv` and `Ks`, one compiled program."""
    mu, x = symmetric_generalized_eigh(-speed_stiffness, stiffness)
    mu, x = mu[::-1], x[:, ::-1]
    positive = mu > 1e-13 * jnp.max(jnp.abs(mu))
    speeds = jnp.where(positive, 1.0 / jnp.sqrt(jnp.where(positive, mu, 1.0)), jnp.inf)
    return speeds, x


def linear_model(
    plate: AbstractPlate, fluid: AbstractFluid | None = None, modes=4, *, damping_ratios=None,
    rayleigh=None, inplane_loads=None, curvature=None,
) -> LinearModel:
    """Assemble the linear model of `plate` in `fluid` with `modes x modes` (or `nx x ny`)
    plate modes.

    **Arguments:**

    - `plate`: a `jaxplate.AbstractPlate` (`Plate`, `LaminatedPlate`, ...).
    - `fluid`: a fluid model such as `jaxplate.PotentialFlow`, or None for vacuum.
    - `modes`: `Ns` (`Ns x Ns` sine modes) or a pair `(nx, ny)` of streamwise and
      spanwise counts (panel flutter needs many streamwise, few spanwise modes).
    - `damping_ratios`: modal damping ratios of the dry modes (`structural_damping`);
      None for an undamped structure.
    - `rayleigh`: `(c_m, c_k)` of Rayleigh damping `c_m Ms + c_k Ks`, added to any modal
      damping.
    - `inplane_loads`: `(Nx, Ny)`, uniform in-plane forces (N/m, tension positive;
      `geometric_stiffness`); the plate must not be buckled at rest.
    - `curvature`: `(kx, ky)` of a shallow shell, 1/m (`kx = z0_xx`), whose membrane
      stiffness (`shell_stiffness`) is added to `Ks`; None for a flat plate.

    **Returns:** a `LinearModel`.

    **Raises:** `ValueError` if `modes` is not a count `>= 1` or a pair of them,
    `plate`/`fluid` have the wrong type, `damping_ratios` has the wrong length,
    `curvature` is not a finite pair, or `inplane_loads` buckle the plate at rest
    (the message gives the buckling load; traced loads: `eqx.error_if`).

    **Warns:** `UserWarning` when float64 is off, and when a potential flow's
    `circulation_modes` is below `max(nx, ny) + 2` (the flow stiffness is then badly
    underestimated: README "Convergence").
    """
    check_plate_and_fluid(plate, fluid)
    modes = canonical_modes(modes)
    _warn_float32()
    _warn_small_circulation_basis(fluid, modes)
    plate = plate.checked()  # traced values too (eqx.error_if)
    fluid = None if fluid is None else fluid.checked()
    if curvature is not None:
        curvature = real_pair("curvature", curvature, "(kx, ky) in 1/m, or None for a flat plate")
    if inplane_loads is not None and len(inplane_loads) != 2:
        raise ValueError(
            f"`inplane_loads` must be a pair (Nx, Ny) in N/m, got {inplane_loads!r}."
        )
    if damping_ratios is not None:
        damping_ratios = checked_input("damping_ratios", damping_ratios, nonnegative=True)
    if rayleigh is not None:
        mass_coeff, stiffness_coeff = rayleigh
        rayleigh = (checked_input("rayleigh mass coefficient", mass_coeff, "1/s", nonnegative=True),
                    checked_input("rayleigh stiffness coefficient", stiffness_coeff, "s",
                                  nonnegative=True))
    if inplane_loads is not None:
        inplane_loads = tuple(
            checked_input(name, x, message=f"`inplane_loads` {name} must be finite (N/m).")
            for name, x in zip(("Nx", "Ny"), inplane_loads))
    inputs = (plate, modes, damping_ratios, rayleigh, inplane_loads, curvature)
    if isinstance(plate, Plate) and is_concrete(inputs):
        # one compiled program; numbers as arrays, so one program for every value
        ms, ks, damping, kg = _compiled_structure(
            plate, modes, *map(_as_arrays, (damping_ratios, rayleigh, inplane_loads)),
            curvature)
    else:
        ms, ks, damping, kg = _structure(*inputs)
    if kg is not None:
        ks = _check_not_buckled(ks, kg, inplane_loads, modes)
    if fluid is None:
        zero = jnp.zeros_like(ms)
        return LinearModel(ms, damping, ks, zero, zero, plate, None, modes, True, curvature)
    fm = fluid.matrices(plate, modes)
    if is_concrete((ms, fm.added_mass)):  # on the host: no eagerly dispatched program
        mass = to_device((np.asarray(ms) + np.asarray(fm.added_mass)).astype(ms.dtype))
    else:
        mass = ms + fm.added_mass
    return LinearModel(mass, damping, ks, fm.speed_damping, fm.speed_stiffness, plate, fluid,
                       modes, fm.conservative, curvature)


def check_plate_and_fluid(plate, fluid) -> None:
    """**Raises:** `ValueError` unless `plate` is an `AbstractPlate` and `fluid` an
    `AbstractFluid` or None."""
    if not isinstance(plate, AbstractPlate):
        raise ValueError(
            "`plate` must be a jaxplate.Plate, jaxplate.LaminatedPlate or another "
            f"jaxplate.AbstractPlate, got {type(plate).__name__}; pass e.g. "
            "jaxplate.Plate(h=0.02)."
        )
    if fluid is not None and not isinstance(fluid, AbstractFluid):
        raise ValueError(
            "`fluid` must be a jaxplate fluid model (jaxplate.PotentialFlow(), "
            f"jaxplate.PistonTheory(mach=...)) or None for vacuum, got "
            f"{type(fluid).__name__}."
        )


def _structure(plate, modes, damping_ratios, rayleigh, inplane_loads, curvature):
    """`(Ms, Ks, C, Kg)`: structural mass, stiffness (with the shell's membrane
    stiffness), damping, and the in-plane loads' stiffness (None without loads)."""
    ms = structural_mass(plate, modes)
    ks = structural_stiffness(plate, modes)
    n = mode_count(modes)
    damping = (jnp.zeros((n, n)) if damping_ratios is None
               else structural_damping(plate, modes, damping_ratios))
    if rayleigh is not None:
        damping = damping + rayleigh_damping(plate, modes, *rayleigh)
    if curvature is not None:
        ks = ks + shell_stiffness(plate, modes, curvature)
    kg = None if inplane_loads is None else geometric_stiffness(plate, modes, *inplane_loads)
    return ms, ks, damping, kg


_compiled_structure = _program_store.stored(
    _structure, compiler_options=_program_store.QUICK_COMPILE)


def _as_arrays(x):
    """`x` (None, a number or array, or a pair of them) with its numbers as arrays."""
    if x is None:
        return None
    if isinstance(x, (tuple, list)):
        return tuple(as_real(v) for v in x)
    return as_real(x)


def _warn_float32() -> None:
    # Python's default filter shows a warning once per call site.
    if not jax.config.jax_enable_x64:
        warnings.warn(
            "jaxplate is computing in float32: jax_enable_x64 is off. Its accuracy "
            "claims are float64 (spectra near a collision are off by ~sqrt(eps) in "
            "float32): call jax.config.update('jax_enable_x64', True) before building "
            "models (the command line does).",
            UserWarning,
            stacklevel=3,
        )


def _warn_small_circulation_basis(fluid, modes) -> None:
    n1 = getattr(fluid, "circulation_modes", None)
    need = max(mode_shape(modes)) + 2
    if n1 is not None and n1 < need:
        what = "`modes`" if isinstance(modes, int) else "max(nx, ny)"
        warnings.warn(
            f"`circulation_modes` = {n1} is below {what} + 2 = {need}: the "
            "circulation basis is too small for the plate basis, so the fluid's added "
            "mass and flow stiffness are badly underestimated (the seed's divergence "
            "speed is 2.1x too high at N1 = 1 with sine modes), and the restabilisation "
            "and flutter speeds want N1 >= Ns + 2 with either basis. Use "
            "circulation_modes >= modes + 2; the sine basis converges like 1/N1, the "
            "edge basis (EdgeBasis) geometrically (README, Accuracy and speed).",
            UserWarning,
            stacklevel=3,
        )


def _check_not_buckled(ks, kg, loads, modes):
    """`Ks + Kg`, checked positive definite (buckling factor: a ratio of diagonals, or
    the generalised eigenvalue of `Ks x = f (-Kg) x` where `Ks` couples the modes)."""
    total = ks + kg
    if is_concrete((ks, kg)):
        d_ks, d_kg, d = (np.diag(np.asarray(x)) for x in (ks, kg, total))
        diagonal = not np.any(np.asarray(ks) - np.diag(d_ks))
        if diagonal and np.any(d <= 0.0):
            # Proportional loading: the loads times `factor` make mode i neutral.
            soft = d_kg < 0.0
            factors = np.where(soft, d_ks / np.where(soft, -d_kg, 1.0), np.inf)
            i = int(np.argmin(factors))
            _raise_buckled(float(factors[i]), i, loads, modes)
        if not diagonal and np.linalg.eigvalsh(np.asarray(total))[0] <= 0.0:
            mu, x = symmetric_generalized_eigh(-kg, ks)
            i = int(np.argmax(np.abs(np.asarray(x[:, -1]))))
            _raise_buckled(1.0 / float(mu[-1]), i, loads, modes)
        return total
    return eqx.error_if(
        total, jnp.linalg.eigvalsh(total)[0] <= 0.0,
        "`inplane_loads` buckle the plate at rest (Ks + Kg is not positive definite): "
        "reduce the compression below the buckling load.",
    )


def _raise_buckled(f: float, i: int, loads, modes):
    mi, mj = mode_label(i, modes)
    nx, ny = (float(x) for x in loads)
    raise ValueError(
        f"`inplane_loads` (Nx, Ny) = ({nx:g}, {ny:g}) N/m buckle the plate at "
        f"rest: Ks + Kg is not positive definite. Along these loads it buckles "
        f"at ({f * nx:.6g}, {f * ny:.6g}) N/m ({f:.4g} times the given loads, "
        f"in mode ({mi},{mj})); reduce the compression "
        "below that."
    )
