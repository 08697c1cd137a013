"""Periodic orbits by shooting (`shooting.py`, DESIGN.md section 10), one compiled
program per orbit; limit cycles of the reduced model in SI units.

Isolated orbits (limit cycles of damped, non-conservative models) are a square
Newton system. A conservative system has a family of orbits, one per energy: an
amplitude `z0[j] = A` fixes the member, one equation is then redundant, and the
system is solved by minimum-norm (least-squares) steps. An orbit is stable when every
non-trivial multiplier lies inside the unit circle (`shooting.floquet`).
"""

from collections.abc import Callable

import diffrax
import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Complex, Float

from .._custom_types import as_real
from .._physics.basis import max_deflection
from .._solution import RESULTS, is_successful, result_name, with_throw
from .._validation import check_count, check_finite, check_positive
from .shooting import (
    CHORD_SIZE,
    Flow,
    Frozen,
    Shooting,
    floquet,
    floquet_tolerance,
    shoot,
    tangent_prediction,
)
from .simulate import simulate


class PeriodicOrbit(eqx.Module):
    """A periodic orbit found by shooting.

    **Fields:**

    - `period`: in the vector field's time unit; the minimal one (an orbit run `k`
      times is reduced: `shooting.shoot`).
    - `initial_state`: `z0` on the section, shape `(m,)`.
    - `states`, `times`: `(num_saves, m)` states at equally spaced times over one
      period, and those times.
    - `floquet_multipliers`: the `m` eigenvalues of the monodromy matrix, by
      descending modulus; `monodromy`: that matrix `d phi_T / d z0`, `(m, m)`.
    - `trivial_multiplier_error`: distance from 1 of the multiplier nearest 1 (a
      measure of the orbit's accuracy).
    - `stable`: every multiplier but the trivial one(s) strictly inside the unit circle.
    - `result`: `successful`, `max_steps_reached`, `diverged` (the residual grew a
      thousandfold, the period left a factor 4 of the guess's, or 8 steps did not
      halve the residual), `nonfinite`, `integration_failed`, or `spurious_root`
      (converged onto an equilibrium).
    - `num_steps`: Newton iterations (chord steps among them: `shooting.shoot`);
      `residual`: the final shooting residual norm.
    """

    period: Float[Array, ""]
    initial_state: Float[Array, " m"]
    states: Float[Array, "k m"]
    times: Float[Array, " k"]
    floquet_multipliers: Complex[Array, " m"]
    monodromy: Float[Array, "m m"]
    trivial_multiplier_error: Float[Array, ""]
    stable: Array
    result: RESULTS
    num_steps: Array
    residual: Float[Array, ""]

    def to_dict(self) -> dict:
        """Plain-Python form for JSON (concrete orbits)."""
        mult = np.asarray(self.floquet_multipliers)
        return {
            "period": float(self.period), "initial_state": np.asarray(self.initial_state).tolist(),
            "floquet_multipliers_abs": np.abs(mult).tolist(),
            "floquet_multipliers": [[float(m.real), float(m.imag)] for m in mult],
            "trivial_multiplier_error": float(self.trivial_multiplier_error),
            "stable": bool(self.stable), "result": result_name(self.result),
            "newton_steps": int(self.num_steps), "residual": float(self.residual),
        }


@eqx.filter_jit
def _shoot(shooting: Shooting, x0, fixed_values, args, ts, *, family: bool, rtol, atol,
           max_steps, tol, chord=None):
    """The shooting solve (`shoot`; `chord`: its choice of steps), the Floquet
    multipliers and the outcome, one program."""
    shot = shoot(shooting, x0, fixed_values, args, ts, family=family, rtol=rtol, atol=atol,
                 max_steps=max_steps, tol=tol, chord=chord)
    x, states, residual = shot.x, shot.states, shot.residual
    z_star = shooting.state(x, fixed_values)
    period_star = x[-1]
    fl = floquet(shot.monodromy, tol=tol, num_trivial=2 if family else 1)
    finite = jnp.all(jnp.isfinite(x)) & jnp.isfinite(residual)
    ok = shot.converged & finite & (period_star > 0)
    # An equilibrium solves the shooting equations for every period: not an orbit.
    spread = jnp.max(jnp.abs(states - z_star[None, :]))
    flat = spread <= 1e-8 * (1.0 + jnp.max(jnp.abs(z_star)))
    failed = RESULTS.where(shot.diverged, RESULTS.diverged, RESULTS.max_steps_reached)
    result = RESULTS.where(
        shot.integrated,
        RESULTS.where(ok, RESULTS.successful,
                      RESULTS.where(finite, failed, RESULTS.nonfinite)),
        RESULTS.integration_failed,
    )
    result = RESULTS.where(ok & flat, RESULTS.spurious_root, result)
    return PeriodicOrbit(
        period=period_star, initial_state=z_star, states=states, times=ts * period_star,
        floquet_multipliers=fl.multipliers, monodromy=shot.monodromy,
        trivial_multiplier_error=fl.trivial_error, stable=fl.stable, result=result,
        num_steps=shot.num_steps, residual=residual,
    )


# The integrator's defaults: tolerances and steps.
RTOL, ATOL, INTEGRATOR_MAX_STEPS = 1e-10, 1e-12, 100_000


@with_throw
def periodic_orbit(
    vector_field: Callable, z0, period, args=None, *, section: int, level: float = 0.0,
    amplitude_index: int | None = None, rtol: float = RTOL, atol: float = ATOL,
    newton_rtol: float = 1e-9, newton_atol: float = 1e-9, max_steps: int = 40, num_saves: int = 65,
    integrator_max_steps: int = INTEGRATOR_MAX_STEPS,
) -> PeriodicOrbit:
    """A periodic orbit of `z' = vector_field(t, z, args)` near `(z0, period)`.

    **Arguments:**

    - `vector_field`: autonomous, diffrax signature `(t, z, args) -> z'`.
    - `z0`: a guessed state on the orbit, `(m,)`; `period`: guess of `T`; `args`:
      passed to `vector_field`.
    - `section`: index `k` of the phase condition `z0[k] = level` (the guess is moved
      onto the section).
    - `amplitude_index`: for a conservative family, the index `j` whose value `z0[j]`
      (from the guess) is held fixed; None for an isolated orbit.
    - `rtol`, `atol`: integrator tolerances; `newton_rtol`, `newton_atol`,
      `max_steps`: Newton's (on its step); `num_saves`: states saved over the period;
      `integrator_max_steps`: diffrax's.

    **Returns:** a `PeriodicOrbit` (check `result`).

    **Raises:** `ValueError` for bad shapes, indices, or non-positive `period`.
    """
    z0 = np.asarray(z0, dtype=float)
    if z0.ndim != 1 or z0.size < 2:
        raise ValueError(f"`z0` must be a 1-D state of size >= 2, got shape {z0.shape}.")
    check_finite("z0", z0)
    check_positive("period", period)
    m = int(z0.size)
    if not (isinstance(section, int) and 0 <= section < m):
        raise ValueError(f"`section` must be a state index in [0, {m}), got {section!r}.")
    if amplitude_index is not None and not (
        isinstance(amplitude_index, int) and 0 <= amplitude_index < m
        and amplitude_index != section
    ):
        raise ValueError(
            f"`amplitude_index` must be a state index in [0, {m}) other than `section`, "
            f"got {amplitude_index!r}."
        )
    check_count("max_steps", max_steps, "Newton steps")
    check_count("num_saves", num_saves, "saved states")
    family = amplitude_index is not None
    fixed = (section,) if not family else (section, amplitude_index)
    fixed_values = np.asarray([level] if not family else [level, z0[amplitude_index]], float)
    shooting = Shooting(Flow(vector_field, float(rtol), float(atol), int(integrator_max_steps)),
                        fixed, m)
    return _shoot(shooting, shooting.unknowns(z0, period), fixed_values, args,
                  np.linspace(0.0, 1.0, num_saves),
                  family=family, rtol=newton_rtol, atol=newton_atol, max_steps=max_steps,
                  tol=floquet_tolerance(rtol))


def system_periodic_orbit(
    system, speed, z0, period, *, section: int | None = None, amplitude_index=None, **kwargs
) -> PeriodicOrbit:
    """`periodic_orbit` of a jaxplate system (`ReducedModel`) at flow speed `speed`.

    State and time are the system's nondimensional ones (`tau = omega_11 t`,
    `z = (theta/h, theta'/(h omega_11))`); `period` likewise. The default
    section is the first velocity coordinate (`p_0 = 0`: the orbit starts at a
    turning point of mode 0).
    """
    n = system.size
    section = n if section is None else section
    # traced: a Python float would be static under jit
    speed = as_real(speed)
    return periodic_orbit(_field(system), z0, period, speed, section=section,
                          amplitude_index=amplitude_index, **kwargs)


def _field(system):
    """The vector field of a jaxplate system, frozen where it can be (`Frozen`)."""
    return Frozen(system) if hasattr(system, "frozen_vector_field") else system.vector_field


class Backbone(eqx.Module):
    """Backbone curve of a conservative model: periodic orbits of one family.

    **Fields:** `amplitudes` (m, of the master mode at the turning point),
    `frequencies` (rad/s), `periods` (s), `orbits` (tuple of `PeriodicOrbit`, in
    the system's nondimensional units), `master` (flat mode index), `speed` (m/s),
    `result` (the first failure, else `successful`).
    """

    amplitudes: np.ndarray
    frequencies: np.ndarray
    periods: np.ndarray
    orbits: tuple
    master: int = eqx.field(static=True)
    speed: float
    result: RESULTS

    def to_dict(self) -> dict:
        return {
            "master": self.master, "speed": float(self.speed),
            "amplitudes_m": self.amplitudes.tolist(),
            "frequencies_rad_s": self.frequencies.tolist(), "periods_s": self.periods.tolist(),
            "result": result_name(self.result),
        }


def backbone(rom, speed, amplitudes, *, master=(1, 1), **kwargs) -> Backbone:
    """Backbone of the conservative `rom` (undamped; vacuum or the seed's flow) at
    `speed`: for each amplitude of the `master` mode (m, at its turning point) the
    periodic orbit of that family and its frequency, each from the previous one
    (the first from the linear mode nearest the master mode).

    **Arguments:** `rom` (a `ReducedModel`), `speed` (m/s), `amplitudes`
    (ascending, m), `master` (`(i, j)` sine mode), and `periodic_orbit` options.

    **Returns:** a `Backbone`.
    """
    n = rom.size
    nx, ny = rom.linear.mode_shape
    i, j = master
    if not (1 <= i <= nx and 1 <= j <= ny):
        raise ValueError(f"`master` must be a mode (i, j) with 1 <= i <= {nx} and "
                         f"1 <= j <= {ny} (the model's (nx, ny) = {(nx, ny)}), got {master}.")
    k = (i - 1) * ny + (j - 1)
    amps = np.asarray(amplitudes, dtype=float)
    if amps.ndim != 1 or amps.size == 0 or np.any(amps <= 0) or np.any(np.diff(amps) <= 0):
        raise ValueError("`amplitudes` must be a non-empty ascending array of positive "
                         "amplitudes (m).")
    h = float(rom.length)
    lam, vec = rom.eigenpairs(speed)
    lam, vec = np.asarray(lam) / float(rom.time_scale), np.asarray(vec)
    upper = np.flatnonzero(lam.imag > 1e-9)
    if upper.size == 0:
        raise ValueError("the linearisation has no oscillatory mode at this speed.")
    weight = np.abs(vec[k, upper]) / np.linalg.norm(vec[:n, upper], axis=0)
    best = upper[np.argmax(weight)]
    omega, v = lam[best].imag, vec[:, best]
    z = np.real(v / v[k])  # master displacement 1, master velocity 0 at t = 0
    period = 2 * np.pi / omega
    orbits, freqs, periods = [], [], []
    result = RESULTS.successful
    for a in amps:
        z0 = z * (a / h) / z[k]
        orbit = system_periodic_orbit(rom, speed, z0, period, section=n + k,
                                      amplitude_index=k, **kwargs)
        orbits.append(orbit)
        if result_name(orbit.result) != "successful":
            result = orbit.result
            freqs.append(np.nan)
            periods.append(np.nan)
            continue
        z, period = np.asarray(orbit.initial_state), float(orbit.period)
        periods.append(period / float(rom.time_scale))
        freqs.append(2 * np.pi / periods[-1])
    return Backbone(amplitudes=amps, frequencies=np.asarray(freqs), periods=np.asarray(periods),
                    orbits=tuple(orbits), master=k, speed=float(speed), result=result)


class LimitCycle(eqx.Module):
    """A limit cycle of the reduced model at one flow speed, in SI units.

    **Fields:** `speed` (m/s), `period` (s), `frequency` (rad/s),
    `max_deflection` (m: the largest `|w|` over a 41 x 41 grid of the plate and
    the 257 saved states of one period), `floquet_multipliers`, `stable`, `result`,
    `orbit` (the `PeriodicOrbit` in the system's nondimensional units),
    `settled_max_deflection` (m, over the last period of the direct integration that
    found the start: a check, to about `settle_tol`; NaN when shooting from a guess
    needed none) and `settling_time` (s, of that integration; NaN likewise).
    """

    speed: float
    period: Float[Array, ""]
    frequency: Float[Array, ""]
    max_deflection: Float[Array, ""]
    floquet_multipliers: Complex[Array, " m"]
    stable: Array
    result: RESULTS
    orbit: PeriodicOrbit
    settled_max_deflection: float
    settling_time: float

    def to_dict(self) -> dict:
        return {
            "speed": float(self.speed), "period_s": float(self.period),
            "frequency_hz": float(self.frequency) / (2 * np.pi),
            "max_deflection_m": float(self.max_deflection),
            "settled_max_deflection_m": float(self.settled_max_deflection),
            "settling_time_s": float(self.settling_time), "stable": bool(self.stable),
            "result": result_name(self.result),
            "floquet_multipliers_abs": np.abs(np.asarray(self.floquet_multipliers)).tolist(),
        }


def settle(rom, speed, start=None, *, chunk_periods=20, max_chunks=60, tol=1e-4):
    """Integrate from `start` (default: a small perturbation along the most unstable
    mode) in chunks of `chunk_periods` linear periods until the peak amplitude changes
    by less than `tol`: `(states of the last chunk, their times, elapsed s, converged)`."""
    n = rom.size
    _, omega, z = _unstable_start(rom, speed, start)
    omega_s = omega * float(rom.time_scale)
    theta, theta_dot = (np.asarray(x) for x in rom.to_si(z))
    duration = chunk_periods * 2 * np.pi / omega_s
    prev, elapsed = None, 0.0
    for _ in range(max_chunks):
        sim = simulate(rom, speed, theta, theta_dot, duration, num_saves=40 * chunk_periods + 1)
        if not bool(sim.successful):
            raise ValueError(
                f"direct integration failed at {float(speed):.6g} m/s ({result_name(sim.result)}"
                "): the motion may not settle on a cycle (a subcritical onset or divergence)."
            )
        elapsed += duration
        zs = np.asarray(sim.z)
        peak = float(np.max(np.abs(zs[-zs.shape[0] // chunk_periods * 2:, :n])))
        theta, theta_dot = np.asarray(sim.theta[-1]), np.asarray(sim.theta_dot[-1])
        if prev is not None and abs(peak - prev) <= tol * peak:
            return zs, np.asarray(sim.ts) * float(rom.time_scale), elapsed, True
        prev = peak
    return zs, np.asarray(sim.ts) * float(rom.time_scale), elapsed, False


def _unstable_start(rom, speed, start):
    """`(growth, angular frequency)` of the fastest-growing mode, and `start` (default:
    a small perturbation along it)."""
    n = rom.size
    lam, vec = (np.asarray(x) for x in rom.eigenpairs(speed))
    k = int(np.argmax(lam.real))
    if start is None and not lam[k].real > 0:
        raise ValueError(
            f"the flat state is stable at {float(speed):.6g} m/s: there is no limit cycle to "
            "settle on from a small perturbation; pass a speed past the Hopf point or a guess."
        )
    omega = abs(lam[k].imag) if abs(lam[k].imag) > 0 else float(rom.time_scale)
    if start is None:
        v = np.real(vec[:, k] / vec[np.argmax(np.abs(vec[:n, k])), k])
        start = 0.01 * v / np.max(np.abs(v[:n]))
    return float(lam[k].real) / float(rom.time_scale), omega / float(rom.time_scale), \
        np.asarray(start, float)


@eqx.filter_jit
def _integrate(flow: Flow, z0, duration, args, ts):
    return flow(z0, duration, args, ts)


def _turns(zs, n):
    """`(fractional indices, states, mode)` at the turning points of the largest mode."""
    k = dominant_mode(zs, n)
    p = zs[:, n + k]
    j = np.flatnonzero((p[:-1] > 0) & (p[1:] <= 0))
    w = p[j] / (p[j] - p[j + 1])
    return j + w, (1 - w)[:, None] * zs[j] + w[:, None] * zs[j + 1], k


def approach(rom, speed, start=None, *, tol=1e-2, periods=4, max_chunks=100):
    """Integrate towards the attracting cycle in chunks of `periods` linear periods
    until the turning-point amplitude changes by less than `tol` per period. While it
    grows, the state is scaled (by at most 3) towards the amplitude the Hopf normal
    form gives, `g = g0 (1 - a^2 / a*^2)` (Kuznetsov 2004, sec. 3.5): `(states of the
    last chunk, their times, integrated time, converged)`."""
    n = rom.size
    growth, omega, z = _unstable_start(rom, speed, start)
    g0 = 2 * np.pi * growth / omega
    flow = Flow(Frozen(rom), 1e-6, 1e-8, 1_000_000)
    duration = periods * 2 * np.pi / omega
    ts = np.linspace(0.0, 1.0, 40 * periods + 1)
    speed = as_real(speed)
    elapsed = 0.0
    for _ in range(max_chunks):
        zs, result = _integrate(flow, as_real(z), duration, speed, ts)
        zs = np.asarray(zs)
        if not is_successful(result, diffrax.RESULTS) or not np.all(np.isfinite(zs)):
            raise ValueError(
                f"direct integration failed at {float(speed):.6g} m/s: the motion may not "
                "settle on a cycle (a subcritical onset or divergence).")
        elapsed += duration
        taus = elapsed - duration + ts * duration
        z = zs[-1]
        _, at, k = _turns(zs, n)
        if at.shape[0] < 3:
            continue
        amp = np.abs(at[:, k])
        change = amp[-1] / amp[-2] - 1
        if abs(change) <= tol:
            return zs, taus, elapsed, True
        g = np.log1p(change)
        if g > 0 and g0 > 0:
            ratio = g / g0
            # Half the normal form's step (in log): it overshoots far from onset.
            z = z * (3.0 if ratio >= 0.9 else (1.0 - ratio) ** -0.25)
    return zs, taus, elapsed, False


def _start_on(zs, taus, n):
    """`(state, period, mode)` at the last turning points of `zs`: a shooting start."""
    idx, at, k = _turns(zs, n)
    if idx.size < 2:
        raise ValueError("the settled motion is not oscillatory: no limit cycle found.")
    t_at = np.interp(idx, np.arange(taus.size), taus)
    return at[-1], float(np.mean(np.diff(t_at[-3:]))), k


@with_throw
def limit_cycle(rom, speed, guess=None, *, settle_tol: float = 1e-2, **kwargs) -> LimitCycle:
    """The limit cycle of the reduced model `rom` at flow speed `speed` (m/s).

    With no guess, the motion is integrated from a small perturbation along the most
    unstable linear mode until its turning-point amplitude changes by less than
    `settle_tol` per period (`approach`), and shooting refines the cycle from a
    turning point of the largest mode; should that fail, the integration goes on
    until the amplitude settles to 1e-4 (`settle`) and shooting starts again.
    `guess` may be a `LimitCycle` or `PeriodicOrbit` of a nearby speed, or `(states,
    period)` in the system's nondimensional units (samples over the guessed cycle,
    or one state on it: `HopfManifold.cycle_guess`). From a `LimitCycle` at another
    speed, at `shooting.CHORD_SIZE` states or more, Newton starts from its tangent
    prediction at `speed` (a natural continuation step: `shooting.tangent_prediction`),
    unless a non-trivial multiplier lies within 0.1 of 1 (the Newton matrix nearly
    singular), and from the guess as it is where that shot fails. Where shooting from
    a stable `LimitCycle` or `PeriodicOrbit` fails, or lands on an unstable orbit of
    more than twice or less than half the guess's amplitude (a step too long for
    Newton, which then ends on another branch), the motion is settled from the
    guess's state as above: that finds the attracting cycle that direct integration
    finds. A shot onto the flat state (`spurious_root`: the cycle has shrunk away), or
    one whose motion settles on no cycle, is returned as it is.

    **Returns:** a `LimitCycle`.

    **Raises:** `ValueError` when there is nothing to settle on (stable flat state,
    failed integration) and no guess.
    """
    n = rom.size
    # 257 states: the largest deflection sampled to 7.5e-5 relative ((pi/256)^2/2).
    kwargs.setdefault("num_saves", 257)
    if guess is None:
        check_positive("settle_tol", settle_tol)
        return _settled_cycle(rom, speed, None, settle_tol, kwargs)
    stable = None  # the guess, where it is a stable cycle
    if isinstance(guess, tuple):
        if len(guess) != 2:
            raise ValueError("a tuple `guess` must be `(states, period)` (nondimensional).")
        zs, period = np.atleast_2d(np.asarray(guess[0], float)), float(guess[1])
        if zs.shape[1:] != (2 * n,) or not np.all(np.isfinite(zs)) or not period > 0:
            raise ValueError(f"`guess` = (states, period) needs finite states of shape "
                             f"(k, {2 * n}) and a positive period, got shape "
                             f"{np.shape(guess[0])} and period {period}.")
        # As for an orbit: the section is the turning point of the largest mode.
        k = dominant_mode(zs, n)
        z0 = zs[int(np.argmax(zs[:, k]))]
    else:
        orbit = guess.orbit if isinstance(guess, LimitCycle) else guess
        if not isinstance(orbit, PeriodicOrbit):
            raise ValueError("`guess` must be a LimitCycle, a PeriodicOrbit, a tuple "
                             "(z0, period) or None.")
        z0, period = np.asarray(orbit.initial_state), float(orbit.period)
        if z0.shape != (2 * n,):
            raise ValueError(f"`guess` is an orbit of {z0.size} states; this model has "
                             f"{2 * n} (guess with a cycle of the same model).")
        k = dominant_mode(orbit.states, n)
        stable = orbit if is_successful(orbit.result) and bool(orbit.stable) else None
    predict = (isinstance(guess, LimitCycle) and is_successful(orbit.result)
               and 2 * n >= _PREDICT_SIZE and float(guess.speed) != float(speed)
               and _regular(orbit))
    if predict:
        orbit = system_periodic_orbit(rom, speed, *_predicted(rom, guess, speed, n + k, kwargs),
                                      section=n + k, **kwargs)
    if not predict or not is_successful(orbit.result):  # from the guess as it is
        orbit = system_periodic_orbit(rom, speed, z0, period, section=n + k, **kwargs)
    # Onto the flat state (`spurious_root`): the cycle has shrunk away, as below a
    # supercritical onset, and settling would decay alike.
    if (stable is not None and result_name(orbit.result) != "spurious_root"
            and not _continues(orbit, stable, n)):
        check_positive("settle_tol", settle_tol)
        try:
            return _settled_cycle(rom, speed, z0, settle_tol, kwargs)
        except ValueError:  # nothing to settle on (it decays or blows up): the shot's
            pass  # outcome stands
    return limit_cycle_of(rom, speed, orbit)


# A continuation step from a stable cycle onto an unstable one is kept only when the
# amplitude changes by less than this factor: a branch that loses stability does so
# continuously, whereas a step too long lands on another, far orbit.
_JUMP = 2.0


def _continues(orbit: PeriodicOrbit, guess: PeriodicOrbit, n: int) -> bool:
    """Whether `orbit`, shot from the stable `guess`, continues the guess's branch:
    converged, and stable or within `_JUMP` of the guess's largest displacement."""
    if not is_successful(orbit.result):
        return False
    if bool(orbit.stable):
        return True
    ratio = np.max(np.abs(np.asarray(orbit.states)[:, :n])) / np.max(
        np.abs(np.asarray(guess.states)[:, :n]))
    return 1.0 / _JUMP <= ratio <= _JUMP


# A continuation step is predicted from this many states on, where Newton takes chord
# steps and a step saved is dear; below, the prediction's program costs more to compile
# than its steps save (benchmarks/results/limit_cycle_predicted_all_sizes.md).
_PREDICT_SIZE = CHORD_SIZE


# A non-trivial multiplier within this distance of 1 makes the Newton matrix nearly
# singular (a fold or a branch point near): the tangent prediction would amplify its
# errors tenfold or more (as at a symmetry-breaking branch point at (12, 2) modes).
_NEAR_SINGULAR = 0.1


def _regular(orbit: PeriodicOrbit) -> bool:
    """Whether no non-trivial multiplier of `orbit` lies within `_NEAR_SINGULAR` of 1."""
    distance = np.sort(np.abs(np.asarray(orbit.floquet_multipliers) - 1.0))
    return distance.size < 2 or bool(distance[1] >= _NEAR_SINGULAR)


def _predicted(rom, cycle: LimitCycle, speed, section: int, kwargs):
    """`(z0, period)` of `cycle` predicted at `speed` to first order
    (`shooting.tangent_prediction`; nondimensional)."""
    z0 = np.asarray(cycle.orbit.initial_state, float)
    flow = Flow(_field(rom), float(kwargs.get("rtol", RTOL)), float(kwargs.get("atol", ATOL)),
                int(kwargs.get("integrator_max_steps", INTEGRATOR_MAX_STEPS)))
    shooting = Shooting(flow, (section,), z0.size)  # the shot's flow
    x = np.asarray(tangent_prediction(
        shooting, shooting.unknowns(z0, cycle.orbit.period), z0[[section]],
        cycle.orbit.monodromy, as_real(cycle.speed), as_real(speed)))
    start = z0.copy()
    start[shooting.free_index] = x[:-1]
    return start, float(x[-1])


def _settled_cycle(rom, speed, start, settle_tol, kwargs) -> LimitCycle:
    """`limit_cycle` by settling from `start` (None: a small perturbation along the
    most unstable mode), then shooting; on to 1e-4 (`settle`) where shooting fails."""
    n = rom.size
    zs, taus, elapsed, _ = approach(rom, speed, start, tol=settle_tol)
    z0, period, k = _start_on(zs, taus, n)
    orbit = system_periodic_orbit(rom, speed, z0, period, section=n + k, **kwargs)
    if not is_successful(orbit.result):
        zs, taus, more, _ = settle(rom, speed, zs[-1])
        elapsed += more * float(rom.time_scale)
        z0, period, k = _start_on(zs, taus, n)
        orbit = system_periodic_orbit(rom, speed, z0, period, section=n + k, **kwargs)
    last = zs[-zs.shape[0] // 4:, :n]  # about the last period
    settled = float(max_deflection(last * float(rom.length), rom.linear.modes).max())
    return limit_cycle_of(rom, speed, orbit, settled, elapsed / float(rom.time_scale))


def dominant_mode(states, n: int) -> int:
    """The mode (index of `z[:n]`) of largest amplitude over `states` `(k, 2n)`."""
    return int(np.argmax(np.max(np.abs(np.asarray(states)[:, :n]), axis=0)))


def limit_cycle_of(rom, speed, orbit: PeriodicOrbit, settled_max_deflection=float("nan"),
                   settling_time=float("nan")) -> LimitCycle:
    """The `LimitCycle` (SI units) of a `PeriodicOrbit` of `rom` at `speed` (m/s)."""
    w11, period = float(rom.time_scale), float(orbit.period)
    theta = np.asarray(orbit.states)[:, :rom.size] * float(rom.length)
    return LimitCycle(  # host arithmetic, transferred: no program compiled for it
        speed=float(speed), period=as_real(period / w11),
        frequency=as_real(2 * np.pi * w11 / period),
        max_deflection=as_real(max_deflection(theta, rom.linear.modes).max()),
        floquet_multipliers=orbit.floquet_multipliers, stable=orbit.stable, result=orbit.result,
        orbit=orbit, settled_max_deflection=settled_max_deflection, settling_time=settling_time,
    )
