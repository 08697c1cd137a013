"""Critical points (divergence, flutter, Hopf) by Newton on regular defining systems.

Every defining system here is written with one bordered scalar (Govaerts 2000,
"Numerical Methods for Bifurcations of Dynamical Equilibria", sec. 3.3): for a
matrix `A` and fixed borders `b`, `c`,

    [[A, b], [c^H, 0]] [x; g] = [0; 1],

`g(A) = 0` exactly when `A` is singular (`x` is then the normalised null vector
`c^H x = 1`), and `g` is smooth through the singularity, so Newton on `g` needs
no eigen-decomposition. The borders are the null vectors of `A` at the initial
guess. Four defining systems, all in time scaled by `omega_11` and speed scaled
by the initial guess:

- divergence: `g(K(V)) = 0`, one equation in `V`;
- coupled-mode flutter of the gyroscopic conservative model (the seed):
  `H(w, V) = -w^2 M + i w V G + K(V)` is Hermitian, so `g` is real with `b = c`;
  flutter onset is the fold of the frequency curve, `g = 0`, `dg/dw = 0`
  (DESIGN.md section 3) - equivalent to `H phi = 0`, `phi^H dH/dw phi = 0`;
- generic Hopf of a damped model: `P(iw) = -w^2 M + i w C(V) + K(V)` singular:
  `Re g = Im g = 0` in `(w, V)`;
- coalescence flutter of an undamped non-conservative model (piston theory with
  no aerodynamic damping): `K(V) - s M` singular with a double real root `s = w^2`:
  `g = 0`, `dg/ds = 0`.

Newton is optimistix's (autodiff Jacobian, quadratic convergence on these
regular systems); the solution is differentiable in every array of the model by
implicit differentiation (`optx.ImplicitAdjoint`), so `jax.grad` of a critical
speed with respect to the plate and fluid parameters just works.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy as jsp
import lineax as lx
import numpy as np
import optimistix as optx
from jaxtyping import Array, Complex, Float

from .._models.linear import LinearModel
from .._models.system import AbstractSystem
from .._solution import RESULTS, result_message, result_name
from .._validation import is_concrete
from .stability import eigenvalue_sweep, stability_map, unstable_counts

KINDS = ("divergence", "coupled_mode_flutter", "hopf", "coalescence_flutter")


class CriticalPoint(eqx.Module):
    """A critical point found by Newton.

    **Fields:**

    - `speed`: m/s (differentiable).
    - `frequency`: rad/s (0 for divergence; differentiable).
    - `mode_shape`: complex modal vector `(N,)`, normalised to unit norm with its
      largest component real.
    - `kind`: one of `KINDS`.
    - `residual_history`: residual norms, initial guess first (nondimensional);
      under `jax.vmap`/`jax.jit` only the first and the last.
    - `num_steps`: Newton iterations.
    - `converged`: True when Newton met its tolerance.
    - `transversality`: reciprocal condition number of the defining system's
      Jacobian at the solution (for divergence `|dg/dV|` over `2 |Kv|`); ~0 for a
      singular (non-transversal) point.
    - `result`: a `jaxplate.RESULTS` item: `successful`, `max_steps_reached`,
      `nonfinite`, `spurious_root` (a zero-frequency root of a flutter system, a
      negative-speed root of the Hopf system, a non-positive `w^2` of coalescence),
      `not_an_onset` (a root of a flutter or Hopf system across which the spectrum's
      unstable count does not change) or `non_transversal` (converged, nearly
      singular).
    - `index`: for a converged divergence point of a concrete conservative model,
      its index in `model.divergence_speeds()` (0 for the first divergence; a
      start far away may land on a distant one); -1 otherwise.
    """

    speed: Float[Array, ""]
    frequency: Float[Array, ""]
    mode_shape: Complex[Array, " n"]
    residual_history: Float[Array, " k"]
    num_steps: Array
    converged: Array
    transversality: Float[Array, ""]
    result: RESULTS
    kind: str = eqx.field(static=True)
    index: Array = eqx.field(default_factory=lambda: jnp.asarray(-1))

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


def _bordered(a, b, c, callback_free: bool = False):
    """`g` and `x` of `[[A, b], [c^H, 0]] [x; g] = [0; 1]` (LU).

    Two forms with the same values where both are finite:

    - `callback_free=False`: lineax's LU (`throw=False`); its derivative raises
      `EquinoxRuntimeError` (through a host callback) when a derivative solve is not
      finite, e.g. at a singular bordered system;
    - `callback_free=True`: the same LU as an implicitly differentiated
      `jax.lax.custom_linear_solve`, free of host callbacks (so a program holding
      it is kept by the persistent compilation cache); any solve, the value's or a
      derivative's, whose solution is not finite is NaN throughout instead (where
      the first form would raise), so the caller can hand such a failure to the
      first form (`solve_critical_point` does).
    """
    n = a.shape[0]
    top = jnp.concatenate([a, b[:, None]], axis=1)
    bottom = jnp.concatenate([jnp.conj(c)[None, :], jnp.zeros((1, 1), a.dtype)], axis=1)
    big = jnp.concatenate([top, bottom], axis=0)
    rhs = jnp.zeros(n + 1, a.dtype).at[n].set(1.0)
    if callback_free:
        sol = _lu_solve(big, rhs)
    else:
        # throw=False: a singular system gives non-finite values, which Newton reports
        # (`nonfinite`, `max_steps_reached`) instead of crashing inside lineax.
        sol = lx.linear_solve(lx.MatrixLinearOperator(big), rhs, solver=lx.LU(),
                              throw=False).value
    return sol[n], sol[:n]


def _lu_solve(matrix, rhs):
    """`matrix^-1 rhs` by LU, differentiated as lineax's LU is (`dx = A^-1 (db - dA
    x)`, transposed with the same factors), NaN throughout when not finite."""

    def all_or_nan(x):
        return jnp.where(jnp.all(jnp.isfinite(x)), x, jnp.nan)

    def solve(_, r):
        return all_or_nan(jsp.linalg.lu_solve(jsp.linalg.lu_factor(matrix), r, trans=0))

    def transpose_solve(_, r):
        return all_or_nan(jsp.linalg.lu_solve(jsp.linalg.lu_factor(matrix), r, trans=1))

    return jax.lax.custom_linear_solve(lambda x: matrix @ x, rhs, solve, transpose_solve)


class _Scaled(eqx.Module):
    """A system with its speed measured in units of `v_scale` (the initial guess), so
    every unknown of a defining system is of order one. Time and state are the
    system's own nondimensional ones (`AbstractSystem`)."""

    system: AbstractSystem
    v_scale: Array

    def mass(self):
        return self.system.mass()

    def damping(self, v):
        return self.system.damping(v * self.v_scale)

    def stiffness(self, v):
        return self.system.stiffness(v * self.v_scale)


# Matrix functions A(y) of the defining systems, y nondimensional.


def _divergence_matrix(y, s: _Scaled):
    return s.stiffness(y[0])


def _pencil(w, v, s: _Scaled):
    """`P(i w) = -w^2 M + i w C(V) + K(V)` (Hermitian when the model is conservative
    and undamped)."""
    return -(w**2) * s.mass() + 1j * w * s.damping(v) + s.stiffness(v)


def _coalescence_matrix(sq, v, s: _Scaled):
    return s.stiffness(v) - sq * s.mass()


def _residual(kind: str, y, args, callback_free: bool = False):
    s, b, c = args
    if kind == "divergence":
        g, _ = _bordered(_divergence_matrix(y, s), b, c, callback_free)
        return jnp.stack([g])
    if kind == "hopf":
        g, _ = _bordered(_pencil(y[0], y[1], s), b, c, callback_free)
        return jnp.stack([g.real, g.imag])
    if kind == "coupled_mode_flutter":
        matrix = _pencil
    else:
        matrix = _coalescence_matrix

    def gfun(p):
        return _bordered(matrix(p, y[1], s), b, c, callback_free)[0].real

    g, dg = jax.jvp(gfun, (y[0],), (jnp.ones_like(y[0]),))
    return jnp.stack([g, dg])


def _matrix_at(kind, y, s):
    if kind == "divergence":
        return _divergence_matrix(y, s)
    if kind == "coalescence_flutter":
        return _coalescence_matrix(y[0], y[1], s)
    return _pencil(y[0], y[1], s)


def _borders(kind, y0, s):
    """Left and right null vectors (smallest singular value) at the guess."""
    a = _matrix_at(kind, y0, s)
    u, _, vh = jnp.linalg.svd(a)
    right = jnp.conj(vh[-1])
    left = u[:, -1]
    if kind == "coupled_mode_flutter":
        left = right  # Hermitian: b = c keeps g real
    return jax.lax.stop_gradient(left), jax.lax.stop_gradient(right)


class _Residual(eqx.Module):
    """The residual of one kind of defining system; equal instances share compiled
    code (a fresh closure per call would recompile every time). `callback_free`
    picks the form of the bordered solve (`_bordered`): by default the one free of
    host callbacks."""

    kind: str = eqx.field(static=True)
    callback_free: bool = eqx.field(static=True, default=True)

    def __call__(self, y, args):
        return _residual(self.kind, y, args, self.callback_free)


@eqx.filter_jit
def _newton_step(fn, solver, y, args, state):
    """One Newton step: the new iterate and state, whether Newton stops, whether it
    stops successfully (compared here: eagerly, an `optx.RESULTS` comparison is a
    program of its own) and the residual norm."""
    f = lambda yy, aa: (fn(yy, aa), None)  # noqa: E731
    y, state, _ = solver.step(f, y, args, {}, state, frozenset())
    done, result = solver.terminate(f, y, args, {}, state, frozenset())
    return y, state, done, result == optx.RESULTS.successful, jnp.linalg.norm(fn(y, args))


@eqx.filter_jit
def _newton_init(fn, solver, y0, args):
    f = lambda yy, aa: (fn(yy, aa), None)  # noqa: E731
    f_struct = jax.eval_shape(lambda: fn(y0, args))
    state = solver.init(f, y0, args, {}, f_struct, None, frozenset())
    return state, jnp.linalg.norm(fn(y0, args))


@eqx.filter_jit
def _begin(fn, solver, frozen, w0):
    """`_start` and `_newton_init` of `fn`'s defining system in one compiled
    function (each is a program of its own otherwise): `y0, b, c, state, r0`."""
    y0, b, c = _start(fn.kind, frozen, w0)
    state, r0 = _newton_init(fn, solver, y0, (frozen, b, c))
    return y0, b, c, state, r0


def _newton_history(fn, solver, y0, args, max_steps, start=None):
    # Compiled start and steps (eager, the residual's small operations are each a
    # program to trace and load). `start`: `(state, r0)` of `_newton_init` when the
    # caller has it (`_begin`).
    state, r0 = _newton_init(fn, solver, y0, args) if start is None else start
    y = y0
    history = [float(r0)]
    done = False
    steps = 0
    while not done and steps < max_steps:
        y, state, done, successful, r = _newton_step(fn, solver, y, args, state)
        history.append(float(r))
        steps += 1
        done = bool(done)
        if not np.isfinite(history[-1]):
            break
    ok = done and bool(successful) and np.isfinite(history[-1])
    return y, np.array(history), steps, ok


def _polish(fn, solver, y, args, max_steps, state=None):
    """`optx.root_find(fn, solver, y, ..., throw=False).value` for a concrete system,
    by the programs compiled for Newton (`_newton_init`, `_newton_step`): the same
    steps, stopping where root_find stops (terminated, a failed linear solve, a
    non-finite iterate, or `max_steps`); its termination test scales the step by the
    new iterate where root_find's scales it by the previous one (they differ by the
    step itself, ~1e-16 relative from a converged point). `state`: an initial state
    of `solver` for this system, where the caller has one (`optx.Newton`'s depends
    on the shapes only, not on the iterate: any start's will do), else
    `_newton_init`'s at `y`."""
    # A non-finite iterate is where root_find stops; never step from one (the
    # lineax form raises on a non-finite linear system).
    if not np.all(np.isfinite(np.asarray(y))):
        return y
    if state is None:
        state, _ = _newton_init(fn, solver, y, args)
    for _ in range(max_steps):
        y, state, done, _, _ = _newton_step(fn, solver, y, args, state)
        if bool(done) or not np.all(np.isfinite(np.asarray(y))):
            break
    return y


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
) -> CriticalPoint:
    """Newton on the defining system of `kind`, from an initial guess.

    **Arguments:**

    - `model`: a `LinearModel`. Its arrays may be traced by `jax.grad` /
      `jax.jacfwd` (the guess must be concrete): the result's `speed` and
      `frequency` are then differentiable by implicit differentiation.
    - `kind`: `"divergence"`, `"coupled_mode_flutter"` (conservative undamped
      models), `"hopf"` (damped models), `"coalescence_flutter"` (undamped
      non-conservative models).
    - `speed_guess` (m/s), `frequency_guess` (rad/s; ignored for divergence):
      e.g. from `stability_map` transitions. Concrete floats, except where the
      model itself is traced by `jax.jit`/`jax.vmap`: there they may be traced
      too (one start per design of a batch; no host-side check of them).
    - `rtol`, `atol`, `max_steps`: Newton settings on the scaled unknowns.
    - `verify`: for a concrete model, check a converged point on the host before
      calling it converged (default True): a flutter or Hopf point must be an
      onset (or end) - the complex unstable count of the spectrum changes across
      it - and a coupled-mode-flutter point a collision of two eigenvalues at
      `i w` on the axis; a divergence point is matched to its index in
      `model.divergence_speeds()`. A point that fails is `RESULTS.not_an_onset`
      with `converged=False`. (`verify=False` only to measure what it catches.)

    **Returns:** a `CriticalPoint` (check `converged` / `status`).

    **Raises:** `ValueError` for an unknown `kind`, a kind that does not fit the
    model, or a non-positive or non-finite guess.
    """
    if kind not in KINDS:
        raise ValueError(f"`kind` must be one of {KINDS}, got {kind!r}.")
    # Traced starts only where the model is traced too (a sweep's batch of starts).
    traced_model = not is_concrete(model)
    v0 = _as_guess("speed_guess", speed_guess, allow_traced=traced_model)
    w0 = _as_guess("frequency_guess", frequency_guess, allow_traced=traced_model)
    if isinstance(v0, float) and not (math.isfinite(v0) and v0 > 0):
        raise ValueError(f"`speed_guess` must be a positive speed in m/s, got {v0}.")
    if kind != "divergence" and isinstance(w0, float) and not (math.isfinite(w0) and w0 > 0):
        raise ValueError(
            f"`frequency_guess` must be a positive frequency in rad/s for {kind}, got {w0}."
        )
    supported = supported_kinds(model)
    if supported is not None and kind not in supported:
        what = "in vacuo" if model.fluid is None else (
            ("conservative" if model.conservative else "non-conservative")
            + (", damped" if _is_damped(model) else ", undamped")
        )
        raise ValueError(
            f"kind={kind!r} does not exist for this model ({what}); its kinds are "
            f"{list(supported) or 'none (no flow: nothing depends on the speed)'}."
        )
    system = model.system()
    dtype = system.mass_inv.dtype
    scaled = _Scaled(system, _scalar(v0, dtype))
    frozen = jax.lax.stop_gradient(scaled)
    w0 = _scalar(w0, dtype)

    solver = optx.Newton(rtol=rtol, atol=atol)
    if is_concrete(frozen):
        # Newton on the callback-free form of the defining system (its compiled
        # programs are kept by the persistent cache). It gives the values of the
        # lineax form wherever that one does not raise; any other outcome is decided
        # by the lineax form, run again from the start, so every failure is the one
        # that form reports.
        fn = _Residual(kind)
        y0, b, c, state0, r0 = _begin(fn, solver, frozen, w0)
        frozen_args = (frozen, b, c)
        y_hist, history, steps, ok = _newton_history(fn, solver, y0, frozen_args, max_steps,
                                                     start=(state0, r0))
        if not ok:
            fn = _Residual(kind, callback_free=False)
            try:
                y_hist, history, steps, ok = _newton_history(fn, solver, y0, frozen_args,
                                                             max_steps)
            except eqx.EquinoxRuntimeError:
                # lineax's derivative of a singular bordered solve raises (it always
                # throws): the start met a degenerate (multiple) singular value.
                return _singular_start(kind, system)
        if is_concrete(scaled):
            # Nothing to differentiate: the steps `optx.root_find` takes from the
            # converged point, by the programs compiled for Newton above.
            y_final = _polish(fn, solver, jnp.asarray(y_hist), frozen_args, max_steps,
                              state=state0)
        else:
            # Differentiable solve from the converged point (one step; implicit adjoint).
            y_final = optx.root_find(
                fn, solver, jax.lax.stop_gradient(jnp.asarray(y_hist)), args=(scaled, b, c),
                max_steps=max_steps, throw=False,
            ).value
        # Host values to device arrays without a program each (`jnp.asarray` of a
        # host value is one).
        history = jax.device_put(history)
        steps = jax.device_put(np.asarray(steps))
        ok = jax.device_put(np.asarray(ok))
    else:  # under jax.vmap / jax.jit: a plain traced Newton solve
        y0, b, c = _start(kind, frozen, w0)
        frozen_args = (frozen, b, c)
        fn = _Residual(kind, callback_free=False)
        sol = optx.root_find(fn, solver, y0, args=(scaled, b, c), max_steps=max_steps,
                             throw=False)
        steps = sol.stats["num_steps"]
        ok = sol.result == optx.RESULTS.successful
        y_final = sol.value
        history = jnp.stack([jnp.linalg.norm(fn(y0, frozen_args)),
                             jnp.linalg.norm(fn(jax.lax.stop_gradient(sol.value), frozen_args))])
    point = _finish(fn, kind, y_final, scaled, frozen, b, c, frozen_args, ok, steps)
    # Set outside the compiled `_finish`: its length (Newton steps + 1) would make
    # one program per step count.
    point = eqx.tree_at(lambda p: p.residual_history, point, history)
    if verify and is_concrete(model) and is_concrete(point.converged) and bool(point.converged):
        point = _verified(model, system, point)
    return point


def _scalar(x, dtype):
    """`x` as a 0-d array of `dtype`: a host number goes to the device without a
    compiled program (`jnp.asarray` of one is a program); a traced one is converted."""
    if isinstance(x, jax.core.Tracer):
        return jnp.asarray(x, dtype=dtype)
    return jax.device_put(np.asarray(x, dtype=dtype))


@eqx.filter_jit
def _start(kind: str, frozen: _Scaled, w0):
    """The initial guess `y0` of the `kind` defining system (speed 1 in units of the
    guess, frequency `w0` rad/s in units of the time scale) and its borders (one
    compiled function: eagerly, its small operations are each a program)."""
    p0 = w0 / frozen.system.time_scale
    if kind == "coalescence_flutter":
        p0 = p0**2
    one = jnp.ones((), frozen.system.mass_inv.dtype)
    y0 = jnp.stack([one]) if kind == "divergence" else jnp.stack([p0 * one, one])
    b, c = _borders(kind, y0, frozen)
    return y0, b, c


def _singular_start(kind: str, system) -> CriticalPoint:
    """The outcome of a Newton solve whose bordered system was singular."""
    dtype = system.mass_inv.dtype
    nan = jnp.asarray(jnp.nan, dtype)
    return CriticalPoint(
        speed=nan, frequency=nan,
        mode_shape=jnp.full(system.size, jnp.nan, jnp.result_type(dtype, jnp.complex64)),
        residual_history=jnp.full(1, jnp.nan, dtype), num_steps=jnp.asarray(0),
        converged=jnp.asarray(False), transversality=jnp.zeros((), dtype),
        result=RESULTS.singular_jacobian, kind=kind,
    )


# Relative speed offsets at which the unstable counts are compared across a point
# (the smallest that shows a change is used: growth is ~sqrt at a collision,
# linear and possibly slow at a Hopf point), and the distance (in omega_11) within
# which two eigenvalues at i w count as a collision.
_ONSET_OFFSETS = (1e-6, 1e-5, 1e-4)
_COLLISION_TOL = 1e-4


def onset_check(model: LinearModel, kind: str, speed: float, frequency: float,
                system=None) -> str | None:
    """Why a root of the `kind` defining system at `speed` (m/s) and `frequency`
    (rad/s) is not an onset of `model`, or None when it is one (host, concrete).

    The complex unstable count must change between `speed (1 -+ d)` for one of
    `_ONSET_OFFSETS` (an onset or an end of flutter / Hopf); for coupled-mode
    flutter two eigenvalues must also meet at `i frequency` on the imaginary axis.
    """
    system = model.system() if system is None else system
    omega = float(model.reference_frequency)
    if not (math.isfinite(speed) and speed > 0):
        return f"speed {speed} m/s is not a positive finite speed"
    change = None
    for d in _ONSET_OFFSETS:
        eigs = eigenvalue_sweep(system, np.array([speed * (1 - d), speed * (1 + d)]))
        before, after = (unstable_counts(e, omega) for e in eigs)
        if before[1] != after[1]:
            change = (before, after)
            break
    if change is None:
        return (f"the unstable counts (real, complex) do not change across {speed:.6g} m/s "
                f"(relative offsets up to {_ONSET_OFFSETS[-1]:g}): not an onset")
    if kind == "coupled_mode_flutter":
        eigs = eigenvalue_sweep(system, np.array([speed]))[0]
        dist = np.sort(np.abs(eigs - 1j * frequency)) / omega
        if not dist[1] < _COLLISION_TOL:
            return (f"no two eigenvalues meet at i*{frequency:.6g} rad/s on the axis "
                    f"(the second nearest is {dist[1]:.1e} omega_11 away)")
    return None


def _verified(model, system, point: CriticalPoint) -> CriticalPoint:
    """`point` checked on the host: `not_an_onset` if it is none, a divergence
    point given its index in `model.divergence_speeds()`."""
    speed = float(point.speed)
    if point.kind == "divergence":
        if not model.conservative:
            return point
        exact = np.asarray(model.divergence_speeds(), dtype=float)
        rel = np.abs(exact - speed) / speed
        k = int(np.argmin(rel)) if exact.size else -1
        if k < 0 or not rel[k] < 1e-8:
            return _not_an_onset(point)
        return eqx.tree_at(lambda p: p.index, point, jax.device_put(np.asarray(k)))
    if onset_check(model, point.kind, speed, float(point.frequency), system) is None:
        return point
    return _not_an_onset(point)


def _not_an_onset(point: CriticalPoint) -> CriticalPoint:
    return eqx.tree_at(lambda p: (p.converged, p.result), point,
                       (jax.device_put(np.asarray(False)), RESULTS.not_an_onset))


@eqx.filter_jit
def _finish(fn, kind, y, scaled, frozen, b, c, frozen_args, ok, steps):
    """The point from Newton's solution: transversality, |V|, |w|, outcome, shape
    (one compiled function: eager, these small operations cost more than Newton).
    Its `residual_history` is a placeholder (`[nan]`), for the caller to set."""
    jac = jax.jacfwd(fn)(jax.lax.stop_gradient(y), frozen_args)
    if jac.size == 1:  # dg/dV against the speed-stiffness scale
        kv = jnp.linalg.norm(frozen.stiffness(1.0) - frozen.stiffness(0.0), 2)
        transversality = jnp.abs(jac[0, 0]) / (2 * kv + 1e-300)
    else:
        sv = jnp.linalg.svd(jac, compute_uv=False)
        transversality = jnp.where(jnp.all(jnp.isfinite(sv)), sv[-1] / sv[0], 0.0)
    # The divergence, fold and coalescence systems are even in the speed (and the
    # pencil P(iw) is conjugated by w -> -w): a root with V < 0 or w < 0 stands for
    # the same point at |V|, |w|. Not the Hopf system: a damped model's C(V) has a
    # part odd in V (aerodynamic damping), so its root at V < 0 is a Hopf point of
    # the reversed flow (measured: 20 of 33 far starts on damped piston theory).
    if kind == "divergence":
        speed = jnp.abs(y[0]) * scaled.v_scale
        frequency = jnp.zeros_like(speed)
        spurious = jnp.asarray(False)
    else:
        speed = jnp.abs(y[1]) * scaled.v_scale
        p = y[0]
        frequency = jnp.abs(jnp.sqrt(p) if kind == "coalescence_flutter" else p)
        # Every divergence point solves the fold system at w = 0 (H real symmetric,
        # g even in w): a converged zero frequency is not a flutter point.
        spurious = jax.lax.stop_gradient(frequency) < _ZERO_FREQUENCY
        if kind == "hopf":
            spurious = spurious | (jax.lax.stop_gradient(y[1]) < 0)
        if kind == "coalescence_flutter":  # s = w^2 <= 0: real pairs meet, no oscillation
            spurious = spurious | ~(jax.lax.stop_gradient(p) > 0)
        frequency = frequency * scaled.system.time_scale
    finite = jnp.all(jnp.isfinite(jax.lax.stop_gradient(y)))
    result = RESULTS.where(
        ok, RESULTS.successful, RESULTS.where(finite, RESULTS.max_steps_reached,
                                              RESULTS.nonfinite)
    )
    result = RESULTS.where(ok & spurious, RESULTS.spurious_root, result)
    result = RESULTS.where(
        ok & ~spurious & (transversality < _TRANSVERSALITY_TOL), RESULTS.non_transversal,
        result,
    )
    ok = ok & ~spurious
    ys = jax.lax.stop_gradient(y)
    _, x = _bordered(_matrix_at(kind, ys, frozen), b, c, fn.callback_free)
    x = x / jnp.linalg.norm(x)
    k = jnp.argmax(jnp.abs(x))
    x = x * jnp.conj(x[k]) / jnp.abs(x[k])
    return CriticalPoint(
        speed=speed,
        frequency=frequency,
        mode_shape=jnp.asarray(x, dtype=jnp.result_type(x.dtype, jnp.complex64)),
        residual_history=jnp.full(1, jnp.nan, speed.dtype),
        num_steps=steps,
        converged=ok,
        transversality=jax.lax.stop_gradient(transversality),
        result=result,
        kind=kind,
    )


def _is_damped(model: LinearModel) -> bool:
    """Structural damping, or a non-conservative speed damping (aerodynamic)."""
    return bool(np.any(np.asarray(model.damping) != 0)) or (
        not model.conservative and bool(np.any(np.asarray(model.speed_damping) != 0))
    )


def supported_kinds(model: LinearModel) -> tuple[str, ...] | None:
    """The defining systems that can have roots for `model` (None when traced).

    In vacuo nothing depends on the speed. A conservative (gyroscopic) model has
    divergence and coupled-mode flutter, and with damping also the Hopf system
    (which has no roots for the seed, DESIGN.md section 3, but is well posed); a
    non-conservative one has no symmetric divergence, and flutters by coalescence
    when undamped or through a Hopf point when damped.
    """
    if not is_concrete(model):
        return None
    if model.fluid is None:
        return ()
    damped = _is_damped(model)
    if model.conservative:
        return ("divergence", "coupled_mode_flutter") + (("hopf",) if damped else ())
    return ("hopf",) if damped else ("coalescence_flutter",)


def _kind_for(transition_kind: str, model: LinearModel) -> str | None:
    if transition_kind in ("divergence", "restabilisation"):
        return "divergence"
    if transition_kind in ("hopf", "hopf_end"):
        return "hopf"
    if transition_kind in ("coupled_mode_flutter", "coalescence_flutter", "flutter_end"):
        return "coupled_mode_flutter" if model.conservative else "coalescence_flutter"
    return None


def critical_points(
    model: LinearModel,
    v_max: float | None = None,
    *,
    v_min: float = 0.0,
    num: int = 201,
    stability=None,
) -> list[tuple[object, CriticalPoint]]:
    """Every divergence, flutter and Hopf point in a speed range, refined by Newton.

    The eigenvalue sweep (`stability_map`) finds and classifies the transitions;
    each is then solved on its defining system. Collisions off the imaginary axis
    (`real_to_complex`, ...) have no defining system here and are left as the
    sweep located them.

    **Arguments:** as `stability_map`; `stability`, an existing `StabilityMap` of
    the same model to reuse.

    **Returns:** list of `(transition, point)` pairs in ascending speed, `point` a
    `CriticalPoint` (or None for transitions without a defining system).
    """
    smap = stability if stability is not None else stability_map(model, v_max, v_min=v_min,
                                                                  num=num)
    out = []
    for t in smap.transitions:
        kind = _kind_for(t.kind, model)
        if kind is None:
            out.append((t, None))
            continue
        point = solve_critical_point(model, kind, t.speed, t.frequency)
        out.append((t, point))
    return out
