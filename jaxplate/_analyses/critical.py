"""Critical points (divergence, flutter, Hopf) by Newton on regular defining systems.

A solve is one compiled program: the start and borders of its defining system
(`defining_systems`), optimistix's Newton with the residual of every iterate
recorded inside the loop, the point's outcome and mode shape, and a check that it
is an onset of the spectrum. The solution is differentiable in every array of the
model by implicit differentiation (`optx.ImplicitAdjoint`); `jax.vmap` maps it
over starts or designs.
"""

import dataclasses
import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Complex, Float

from .. import _program_store
from .._custom_types import to_device
from .._models.linear import LinearModel
from .._solution import RESULTS, is_successful, result_message, result_name
from .._validation import is_concrete
from .defining_systems import KINDS, Residual, ScaledSystem, bordered, matrix_at, newton_start
from .eigencounts import onset_kind, unstable_counts
from .stability import Transition, second_order, spectrum, stability_map


class CriticalPoint(eqx.Module):
    """A critical point found by Newton.

    **Fields:**

    - `speed`: m/s (differentiable).
    - `frequency`: rad/s (0 for divergence; differentiable).
    - `mode_shape`: complex modal vector `(N,)`, normalised to unit norm with its
      largest component real.
    - `kind`: one of `KINDS`.
    - `residual_history`: residual norms of the Newton iterates, initial guess first
      (nondimensional); under `jax.vmap`/`jax.jit` padded with NaN to
      `max_steps + 1` entries.
    - `num_steps`: Newton iterations.
    - `transversality`: reciprocal condition number of the defining system's
      Jacobian at the solution (for divergence `|dg/dV|` over `2 |Kv|`); ~0 for a
      singular (non-transversal) point.
    - `result`: a `jaxplate.RESULTS` item (`status` explains it): `successful`,
      `max_steps_reached`, `diverged`, `nonfinite` (a non-finite model),
      `singular_jacobian` (at the start), `spurious_root` (a zero-frequency flutter
      root, a negative-speed Hopf root, a non-positive `w^2` of coalescence),
      `not_an_onset` (see `verify`), `non_transversal` (converged, nearly singular)
      or, from `critical_speeds`, `other_branch`.
    - `index`: for a converged divergence point of a conservative model, its index
      in `model.divergence_speeds()` (0 for the first divergence; a start far away
      may land on a distant one); -1 otherwise.
    """

    speed: Float[Array, ""]
    frequency: Float[Array, ""]
    mode_shape: Complex[Array, " n"]
    residual_history: Float[Array, " k"]
    num_steps: Array
    transversality: Float[Array, ""]
    result: RESULTS
    kind: str = eqx.field(static=True)
    index: Array = eqx.field(default_factory=lambda: jnp.asarray(-1))

    @property
    def converged(self) -> Array:
        """True where the result is `successful` (a boolean array)."""
        return is_successful(self.result)

    @property
    def status(self) -> str:
        """A one-line verdict with what to try when Newton failed (concrete points)."""
        name = result_name(self.result)
        if name == "successful":
            which = ""
            if self.kind == "divergence" and int(self.index) >= 0:
                which = (f" (divergence {int(self.index)} of model.divergence_speeds(), "
                         "0 the first)")
            return f"{self.kind}: converged in {int(self.num_steps)} Newton steps{which}"
        where = f" after {int(self.num_steps)} Newton steps"
        if name == "non_transversal":
            where = f" (transversality {float(self.transversality):.1e})"
        return f"{self.kind}: {name}{where}. {result_message(self.result)}"

    def to_dict(self) -> dict:
        """Plain-Python form for JSON (concrete points)."""
        return {
            "kind": self.kind,
            "speed": float(self.speed),
            "frequency_hz": float(self.frequency) / (2 * math.pi),
            "converged": bool(self.converged),
            "result": result_name(self.result),
            "newton_steps": int(self.num_steps),
            "transversality": float(self.transversality),
            "index": int(self.index),
            "residual_history": np.asarray(self.residual_history).tolist(),
        }


# Nondimensional frequency (in omega_11) below which a flutter root is the
# spurious w = 0 root; a reciprocal condition number below which a point is
# reported as not transversal.
_ZERO_FREQUENCY = 1e-6
_TRANSVERSALITY_TOL = 1e-8
# Relative speed offsets at which the unstable counts are compared across a point
# (the smallest that shows a change decides: growth is ~sqrt at a collision,
# linear and possibly slow at a Hopf point), the distance (in omega_11) within
# which two eigenvalues at i w count as a collision, and the relative distance
# within which a divergence root is one of `divergence_speeds()`.
_ONSET_OFFSETS = (1e-6, 1e-5, 1e-4)
_COLLISION_TOL = 1e-4
_DIVERGENCE_MATCH = 1e-8
# Relative width to which `critical_points` bisects a transition before Newton.
_START_RTOL = 1e-4


class _RecordingNewton(optx.AbstractRootFinder):
    """`optx.Newton` that records `|f|` of every iterate in its state: the residual
    history comes out of the one compiled solve. `fn` returns `(f, |f|)` (aux)."""

    newton: optx.Newton
    max_steps: int = eqx.field(static=True)

    rtol = property(lambda self: self.newton.rtol)
    atol = property(lambda self: self.newton.atol)
    norm = property(lambda self: self.newton.norm)

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        inner = self.newton.init(fn, y, args, options, f_struct, aux_struct, tags)
        history = jnp.full(self.max_steps + 1, jnp.nan, aux_struct.dtype)
        return inner, history, jnp.asarray(0)

    def step(self, fn, y, args, options, state, tags):
        inner, history, k = state
        y, inner, aux = self.newton.step(fn, y, args, options, inner, tags)
        # `aux` is `|f|` at the iterate this step started from.
        return y, (inner, history.at[k].set(aux), k + 1), aux

    def terminate(self, fn, y, args, options, state, tags):
        return self.newton.terminate(fn, y, args, options, state[0], tags)

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return self.newton.postprocess(fn, y, aux, args, options, state[0], tags, result)


def _onset_evidence(system, kind: str, speed, frequency,
                    structure: bool = False) -> tuple[Array, Array]:
    """Whether the complex unstable count changes across `speed` (m/s) for one of
    `_ONSET_OFFSETS`, and for coupled-mode flutter the distance (in omega_11) from
    `i frequency` of the second-nearest eigenvalue (0 for other kinds). Traced; not
    differentiated. `structure`: the model has no velocity terms (`spectrum`)."""
    speed, frequency = jax.lax.stop_gradient((speed, frequency))
    speed = jnp.where(jnp.isfinite(speed) & (speed > 0), speed, jnp.ones_like(speed))
    offsets = jnp.asarray(_ONSET_OFFSETS, speed.dtype)

    def complex_count(v):
        return unstable_counts(spectrum(system, v, structure), system.time_scale)[1]

    def body(carry):
        i, _ = carry
        return i + 1, (complex_count(speed * (1 - offsets[i]))
                       != complex_count(speed * (1 + offsets[i])))

    _, changed = jax.lax.while_loop(lambda c: (c[0] < offsets.size) & ~c[1], body, (0, False))
    distance = jnp.zeros((), speed.dtype)
    if kind == "coupled_mode_flutter":
        eigs = spectrum(system, speed, structure) / system.time_scale
        p = frequency / system.time_scale
        distance = jnp.sort(jnp.abs(eigs - 1j * p))[1]
    return changed, distance


def _newton(model: LinearModel, kind: str, v0, w0, rtol: float, atol: float,
            max_steps: int):
    """Newton on the defining system of `kind` from `(v0, w0)`, traced: the solution
    (differentiable in `model` by `optx.ImplicitAdjoint`) and what the outcome of the
    solve is judged by."""
    system = model.system()
    frozen, y0, (b, c) = newton_start(kind, system, v0, w0)
    scaled = ScaledSystem(system, frozen.v_scale)  # differentiable in the model
    solver = _RecordingNewton(optx.Newton(rtol=rtol, atol=atol), max_steps)
    sol = optx.root_find(Residual(kind), solver, y0, args=(scaled, b, c), has_aux=True,
                         max_steps=max_steps, throw=False)
    return sol, system, frozen, y0, b, c


def _speed(y, v_scale):
    # `V / v_scale` is the last unknown. The divergence, fold and coalescence systems
    # are even in V (and P(iw) is conjugated by w -> -w): a root at V < 0 or w < 0 is
    # the point at |V|, |w|. Not so the Hopf system (`spurious_root`): C(V) has a part
    # odd in V, and its root at V < 0 is a Hopf point of the reversed flow.
    return jnp.abs(y[-1]) * v_scale


@eqx.filter_jit
def critical_speed(model: LinearModel, kind: str, v0, w0, rtol: float = 1e-13,
                   atol: float = 1e-13, max_steps: int = 30):
    """The speed (m/s) Newton converges to from `(v0, w0)` (arrays: floats would be
    compiled in), and nothing else: for gradients of points already found and
    checked (`sensitivity`), it skips what `solve_critical_point` adds (outcome,
    onset check, mode shape, history)."""
    sol, _, frozen, *_ = _newton(model, kind, v0, w0, rtol, atol, max_steps)
    return _speed(sol.value, frozen.v_scale)


def _critical_point(model: LinearModel, kind: str, v0, w0, rtol: float, atol: float,
                    max_steps: int, verify: bool, structure: bool = False) -> CriticalPoint:
    """The whole solve of one point, traced (one compiled program per kind)."""
    sol, system, frozen, y0, b, c = _newton(model, kind, v0, w0, rtol, atol, max_steps)
    fn = Residual(kind)
    frozen_args = (frozen, b, c)
    r0 = fn(y0, frozen_args)[1]
    y = sol.value
    ys = jax.lax.stop_gradient(y)
    steps = sol.stats["num_steps"]
    history = sol.state[1].at[steps].set(fn(ys, frozen_args)[1])
    ok = sol.result == optx.RESULTS.successful

    jac = jax.jacfwd(lambda yy: fn(yy, frozen_args)[0])(ys)
    if jac.size == 1:  # dg/dV against the speed-stiffness scale
        kv = jnp.linalg.norm(frozen.stiffness(1.0) - frozen.stiffness(0.0), 2)
        transversality = jnp.abs(jac[0, 0]) / (2 * kv + 1e-300)
    else:  # 0 where the Jacobian is singular or not finite
        transversality = jnp.nan_to_num(1.0 / jnp.linalg.cond(jac))
    speed = _speed(y, frozen.v_scale)
    if kind == "divergence":
        frequency = jnp.zeros_like(speed)
        spurious = jnp.asarray(False)
    else:
        p = y[0]
        frequency = jnp.abs(jnp.sqrt(p) if kind == "coalescence_flutter" else p)
        # Every divergence point solves the fold system at w = 0 (H real symmetric,
        # g even in w): a converged zero frequency is not a flutter point.
        spurious = jax.lax.stop_gradient(frequency) < _ZERO_FREQUENCY
        if kind == "hopf":
            spurious = spurious | (ys[1] < 0)
        if kind == "coalescence_flutter":  # s = w^2 <= 0: real pairs meet, no oscillation
            spurious = spurious | ~(ys[0] > 0)
        frequency = frequency * system.time_scale
    # Iterates that do not stay finite have diverged; a start of non-finite residual
    # is a singular bordered system (a multiple smallest singular value), or a
    # non-finite model.
    finite = jnp.all(jnp.isfinite(ys))
    result = RESULTS.where(ok, RESULTS.successful,
                           RESULTS.where(finite, RESULTS.max_steps_reached, RESULTS.diverged))
    inputs_finite = jnp.all(jnp.isfinite(matrix_at(kind, y0, frozen)))
    result = RESULTS.where(jnp.isfinite(r0), result, RESULTS.where(
        inputs_finite, RESULTS.singular_jacobian, RESULTS.nonfinite))
    result = RESULTS.where(ok & spurious, RESULTS.spurious_root, result)
    result = RESULTS.where(ok & ~spurious & (transversality < _TRANSVERSALITY_TOL),
                           RESULTS.non_transversal, result)
    index = jnp.asarray(-1)
    if verify and kind == "divergence" and model.conservative:
        exact = jax.lax.stop_gradient(model.divergence_speeds())
        sp = jax.lax.stop_gradient(speed)
        rel = jnp.abs(exact - sp) / sp
        k = jnp.argmin(jnp.where(jnp.isnan(rel), jnp.inf, rel))
        matched = rel[k] < _DIVERGENCE_MATCH
        good = result == RESULTS.successful
        index = jnp.where(good & matched, k, -1)
        result = RESULTS.where(good & ~matched, RESULTS.not_an_onset, result)
    elif verify and kind != "divergence":
        changed, distance = _onset_evidence(system, kind, speed, frequency, structure)
        onset = changed & (distance < _COLLISION_TOL)  # distance 0 but for coupled-mode flutter
        result = RESULTS.where((result == RESULTS.successful) & ~onset, RESULTS.not_an_onset,
                               result)
    _, x = bordered(matrix_at(kind, ys, frozen), b, c)
    x = x / jnp.linalg.norm(x)
    k = jnp.argmax(jnp.abs(x))
    x = x * jnp.conj(x[k]) / jnp.abs(x[k])
    return CriticalPoint(
        speed=speed,
        frequency=frequency,
        mode_shape=jnp.asarray(x, dtype=jnp.result_type(x.dtype, jnp.complex64)),
        residual_history=history,
        num_steps=steps,
        transversality=jax.lax.stop_gradient(transversality),
        result=result,
        kind=kind,
        index=index,
    )


@_program_store.stored(compiler_options=_program_store.QUICK_COMPILE)
def _solve(model, kind, v0, w0, rtol, atol, max_steps, verify, throw, structure):
    point = _critical_point(model, kind, v0, w0, rtol, atol, max_steps, verify, structure)
    if throw:
        point = eqx.tree_at(lambda p: p.speed, point, point.result.error_if(
            point.speed, point.result != RESULTS.successful))
    return point


def _trimmed(point: CriticalPoint) -> CriticalPoint:
    """A concrete point with its residual history cut to the steps taken (host)."""
    steps = int(point.num_steps)
    history = np.asarray(point.residual_history)[: steps + 1]
    return dataclasses.replace(point, residual_history=to_device(history))


def _as_guess(name: str, x, allow_traced: bool = False):
    """A concrete float from a number or a (grad-)traced value's primal; with
    `allow_traced`, a jit/vmap-traced scalar is returned as it is (a batch of
    starts, one per design of a `jaxplate.sweep`)."""
    try:
        shape = np.shape(x)
    except Exception:  # noqa: BLE001 - anything without a shape is not a number
        shape = None
    if shape != ():
        what = f"an array of shape {shape}" if shape is not None else type(x).__name__
        raise ValueError(
            f"`{name}` must be a scalar, got {what}: solve one point per call (or loop "
            "over the guesses)."
        )
    if np.iscomplexobj(x):
        raise ValueError(f"`{name}` must be real, got {x!r}.")
    if isinstance(x, jax.core.Tracer):
        try:
            return float(jax.lax.stop_gradient(x))
        except Exception:  # noqa: BLE001 - a jit/vmap tracer has no value
            if allow_traced:
                return x
            raise ValueError(
                f"`{name}` must be concrete (a float, not traced by jit or vmap): it only "
                "starts Newton; pass it outside the transform."
            ) from None
    try:
        return float(x)
    except (TypeError, ValueError):
        raise ValueError(f"`{name}` must be a real number, got {x!r}.") from None


def solve_critical_point(
    model: LinearModel,
    kind: str,
    speed_guess,
    frequency_guess=0.0,
    *,
    rtol: float = 1e-13,
    atol: float = 1e-13,
    max_steps: int = 30,
    verify: bool = True,
    throw: bool = False,
) -> CriticalPoint:
    """Newton on the defining system of `kind`, from an initial guess: one compiled
    program (start, Newton, outcome and the onset check).

    **Arguments:**

    - `model`: a `LinearModel`. Its arrays may be traced by `jax.grad` /
      `jax.jacfwd` / `jax.vmap` / `jax.jit`: `speed` and `frequency` are then
      differentiable by implicit differentiation.
    - `kind`: `"divergence"`, `"coupled_mode_flutter"` (conservative undamped
      models), `"hopf"` (damped models), `"coalescence_flutter"` (undamped
      non-conservative models).
    - `speed_guess` (m/s), `frequency_guess` (rad/s; ignored for divergence):
      e.g. from `stability_map` transitions. Concrete floats, or traced where the
      model is traced by `jax.jit`/`jax.vmap` too (one start per design).
    - `rtol`, `atol`, `max_steps`: Newton settings on the scaled unknowns.
    - `verify`: a converged flutter or Hopf point must be an onset (or end): the
      complex unstable count changes across it, and for coupled-mode flutter two
      eigenvalues meet at `i w`; a divergence point of a conservative model must be
      one of `model.divergence_speeds()` (its `index`). A point that fails is
      `RESULTS.not_an_onset` (default True; False only to measure what it catches).
    - `throw`: as optimistix's: raise the result's message when the point is not
      `successful` (default False: the point carries its `result`).

    **Returns:** a `CriticalPoint` (check `converged` / `status`).

    **Raises:** `ValueError` for an unknown `kind`, a kind that does not fit the
    model, or a non-positive or non-finite guess.
    """
    # Traced starts only where the model is traced too (a sweep's batch of starts).
    v0, w0 = _start(model, kind, speed_guess, frequency_guess, not is_concrete(model))
    point = _solve(model, kind, _host(v0), _host(w0), rtol, atol, max_steps, verify, throw,
                   second_order(model))
    return _trimmed(point) if is_concrete(point) else point


def _host(x):
    """A host float as a 0-d NumPy array (traced by `filter_jit`, not compiled in)."""
    return np.asarray(x, dtype=float) if isinstance(x, float) else x


def _start(model, kind, v, w, allow_traced=False, names=("speed_guess", "frequency_guess")):
    """The checked start `(v, w)` of a `kind` point of `model` (`_as_guess` of each),
    refusing a kind that is unknown or has no roots for a concrete model: in vacuo
    nothing depends on the speed; a conservative model has divergence and
    coupled-mode flutter, and when damped the Hopf system (no roots for the seed,
    DESIGN.md section 3, but well posed); a non-conservative one flutters by
    coalescence when undamped, through a Hopf point when damped."""
    if kind not in KINDS:
        raise ValueError(f"`kind` must be one of {KINDS}, got {kind!r}.")
    v, w = _as_guess(names[0], v, allow_traced), _as_guess(names[1], w, allow_traced)
    if isinstance(v, float) and not (math.isfinite(v) and v > 0):
        raise ValueError(f"`{names[0]}` must be a positive speed in m/s, got {v}.")
    if kind != "divergence" and isinstance(w, float) and not (math.isfinite(w) and w > 0):
        raise ValueError(
            f"`{names[1]}` must be a positive frequency in rad/s for {kind}, got {w}."
        )
    if not is_concrete(model):
        return v, w
    damped = model.damped
    if model.fluid is None:
        supported = ()
    elif model.conservative:
        supported = ("divergence", "coupled_mode_flutter") + (("hopf",) if damped else ())
    else:
        supported = ("hopf",) if damped else ("coalescence_flutter",)
    if kind not in supported:
        what = "in vacuo" if model.fluid is None else (
            ("conservative" if model.conservative else "non-conservative")
            + (", damped" if damped else ", undamped")
        )
        raise ValueError(
            f"kind={kind!r} does not exist for this model ({what}); its kinds are "
            f"{list(supported) or 'none (no flow: nothing depends on the speed)'}."
        )
    return v, w


def system_kind(transition_kind: str, model: LinearModel) -> str | None:
    """The defining system (one of `KINDS`) that refines a stability-map transition
    of kind `transition_kind` of `model`, or None (a collision off the axis)."""
    if transition_kind in ("divergence", "restabilisation"):
        return "divergence"
    if transition_kind in ("hopf", "hopf_end"):
        return "hopf"
    if transition_kind in ("coupled_mode_flutter", "coalescence_flutter", "flutter_end"):
        return onset_kind(False, model.conservative)
    return None


def critical_points(
    model: LinearModel,
    v_max: float | None = None,
    *,
    v_min: float = 0.0,
    num: int = 201,
    stability=None,
) -> list[tuple[Any, CriticalPoint | None]]:
    """Every divergence, flutter and Hopf point in a speed range, refined by Newton.

    `stability_map` finds and classifies the transitions (bisected only to a Newton
    start); those of each defining system are solved by one compiled program, and
    each transition moves to its point where Newton converged (a given
    `stability` map's transitions are returned as they are). Collisions off the
    imaginary axis (`real_to_complex`, ...) have no defining system.

    **Arguments:** as `stability_map`; `stability`, an existing `StabilityMap` of
    the same model to reuse.

    **Returns:** list of `(transition, point)` pairs in ascending speed, `point` a
    `CriticalPoint` (or None for transitions without a defining system).
    """
    smap = stability if stability is not None else stability_map(
        model, v_max, v_min=v_min, num=num, rtol=_START_RTOL)
    transitions = list(smap.transitions)
    kinds = [system_kind(t.kind, model) for t in transitions]
    points: dict[int, CriticalPoint] = {}
    for kind in dict.fromkeys(k for k in kinds if k is not None):
        members = [i for i, k in enumerate(kinds) if k == kind]
        for i, p in zip(members, solve_critical_points(
                model, kind, [transitions[i].speed for i in members],
                [transitions[i].frequency for i in members])):
            points[i], t = p, transitions[i]
            if stability is None and bool(p.converged):
                frequency = float(p.frequency) if t.frequency else 0.0
                transitions[i] = Transition(float(p.speed), t.kind, t.before, t.after, frequency)
    return [(t, points.get(i)) for i, t in enumerate(transitions)]


def solve_critical_points(model: LinearModel, kind: str, speed_guesses, frequency_guesses, *,
                          rtol: float = 1e-13, atol: float = 1e-13, max_steps: int = 30,
                          verify: bool = True) -> list[CriticalPoint]:
    """`solve_critical_point` from several starts of one kind (concrete `model` and
    guesses), each by `solve_critical_point`'s own program: one compiled program per
    kind whatever the number of starts. In the guesses' order."""
    speed_guesses, frequency_guesses = list(speed_guesses), list(frequency_guesses)
    if len(speed_guesses) != len(frequency_guesses):
        raise ValueError("`speed_guesses` and `frequency_guesses` must have one entry each "
                         f"per start, got {len(speed_guesses)} and {len(frequency_guesses)}.")
    starts = [_start(model, kind, v, w, names=("speed_guesses", "frequency_guesses"))
              for v, w in zip(speed_guesses, frequency_guesses)]
    structure = second_order(model)
    return [_trimmed(_solve(model, kind, _host(v0), _host(w0), rtol, atol, max_steps, verify,
                            False, structure)) for v0, w0 in starts]
