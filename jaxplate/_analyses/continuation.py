"""Pseudo-arclength continuation of `F(u, p) = 0`: one engine for every branch.

A branch of solutions of `F(u, p) = 0`, `u` in R^n, `p` a scalar parameter, is
followed by its arclength (Keller 1977; Allgower & Georg, *Numerical Continuation
Methods*, 1990, ch. 2 and 9; Doedel, *AUTO* notes, sec. 2):

- tangent: the unit null vector `t` of `[F_u F_p]` (from a QR factorisation of its
  transpose), oriented so that `<t, t_prev> > 0`;
- predictor: `x_pred = x + ds t` with `x = (u, p)`;
- corrector: chord Newton on the augmented system `F(x) = 0`, `<t, x - x_pred> = 0`,
  whose Jacobian `[[F_u, F_p], [t^T]]` stays regular at folds, so folds are passed
  through; its matrix is the last point's (formed for its tangent), so a step costs
  one Jacobian and a few residuals;
- step control: a step is rejected (and `ds` halved) when the corrector fails,
  moves the point by more than `ds`, or the tangent turns by more than `max_turn`;
  after a corrector that converged in few iterations `ds` grows, up to `ds_max`.
  Below `ds_min` the continuation stops (`RESULTS.step_size_too_small`); a step
  past `[p_min, p_max]` is replaced by the point on the bound
  (`RESULTS.left_parameter_range`); at `max_points` points it stops with
  `RESULTS.max_steps_reached`.

Events between consecutive points come from test functions (Allgower & Georg,
sec. 8.1; Govaerts 2000, sec. 3.1): a fold where the tangent's `p` component
changes sign, a branch point where `det [[F_u, F_p], [t^T]]` changes sign (it
keeps its sign through folds). Each is located by a secant (Illinois) iteration
along the segment between the two points, each iterate a corrected point of the
branch in a local parametrisation (Rheinboldt 1986, PITCON: the coordinate that
changes most along the segment held fixed). When the problem provides
`stability`, changes of its unstable counts are located by bisection and named
with `EVENTS` (an increase of the real count is a `divergence`, its decrease a
`restabilisation`, ...).

The solver is `init / step / terminate` (as `optimistix.AbstractIterativeSolver`),
run by one jitted `lax.while_loop` that fills fixed-size buffers (with the counts
when the problem's `linearise` gives them). Event location and the `stability` of
other problems (host-side eigenvalue sweeps) run afterwards, on the host.
"""

import abc
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .. import _program_store
from .._solution import ONSET_KINDS, RESULTS, event_name, result_message, result_name, with_throw
from .._validation import check_count, check_finite, check_positive
from .eigencounts import transition_kind


class AbstractContinuationProblem(eqx.Module):
    """A problem `F(u, p) = 0` to continue in the scalar parameter `p`.

    **Abstract members:**

    - `residual(u, p, args)`: `F`, shape `(n,)` for `u` of shape `(n,)` and scalar
      `p`; traceable JAX code (its Jacobians are taken by autodiff).
    - `stability(u, p)`: `(real_unstable, complex_unstable)` counts at a point of
      the branch (concrete values, evaluated on the host), or `None` when the
      problem has no notion of stability; further entries are allowed (they
      take part in detecting changes, not in `stable`). `stability_batch` gives
      them at many points at once (default: one `stability` call per point).

    `stability_event` names a change of the counts (default: an equilibrium's);
    `linearise` gives `[F_u F_p]` (default: autodiff) and, optionally, the counts
    from the same computation (traceable), so that the branch's points need no
    `stability` call.
    """

    @abc.abstractmethod
    def residual(self, u, p, args) -> Float[Array, " n"]:
        """`F(u, p)`."""

    @abc.abstractmethod
    def stability(self, u, p) -> tuple[int, int] | None:
        """Unstable counts `(real, complex)` at `(u, p)`, or None."""

    def linearise(self, x, args):
        """`([F_u F_p] at x = (u, p), counts as an int array or None)`, traceable."""
        return jax.jacfwd(lambda y: self.residual(y[:-1], y[-1], args))(x), None

    def stability_batch(self, us, ps) -> list:
        """`stability` at the points `us` `(S, n)`, `ps` `(S,)`: a list of its values."""
        return [self.stability(u, p) for u, p in zip(us, ps)]

    def stability_event(self, before: tuple, after: tuple, onset: str) -> str:
        """The `EVENTS` name of a change of the counts (default: an equilibrium's)."""
        return transition_kind(before, after, False, onset == "hopf",
                         onset == "coupled_mode_flutter")


class BranchEvent(eqx.Module):
    """An event on a branch, between points `index` and `index + 1`.

    **Fields:** `name` (an `EVENTS` member name, static), `index`, `parameter`
    (located `p`), `state` (located `u`).
    """

    index: int
    parameter: float
    state: np.ndarray
    name: str = eqx.field(static=True)

    def __check_init__(self):
        event_name(self.name)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "index": int(self.index),
            "parameter": float(self.parameter),
            "state": np.asarray(self.state).tolist(),
        }


class Branch(eqx.Module):
    """A continued branch of `F(u, p) = 0`: the result of `continuation`.

    **Fields:**

    - `parameter`: `(K,)` values of `p` in arclength order.
    - `states`: `(K, n)` values of `u`.
    - `tangents`: `(K, n + 1)` unit tangents of `(u, p)`, oriented along the branch.
    - `newton_steps`: `(K,)` corrector Newton steps of each point.
    - `real_unstable`, `complex_unstable`, `stable`: `(K,)` from the problem's
      `stability`, or None when it provides none.
    - `events`: tuple of `BranchEvent` (folds, branch points, stability changes),
      in arclength order.
    - `result`: a `RESULTS` item: why the continuation stopped.
    - `num_points` (`K`), `num_rejected` (steps rejected by the step control).
    """

    parameter: np.ndarray
    states: np.ndarray
    tangents: np.ndarray
    newton_steps: np.ndarray
    real_unstable: np.ndarray | None
    complex_unstable: np.ndarray | None
    stable: np.ndarray | None
    events: tuple
    result: RESULTS
    num_points: int
    num_rejected: int

    def events_named(self, name: str) -> tuple:
        """The events of one `EVENTS` kind."""
        event_name(name)
        return tuple(e for e in self.events if e.name == name)

    def to_dict(self) -> dict:
        """Plain-Python form for JSON."""

        def opt(a):
            return None if a is None else np.asarray(a).tolist()

        return {
            "result": result_name(self.result),
            "message": result_message(self.result),
            "num_points": int(self.num_points),
            "num_rejected": int(self.num_rejected),
            "parameter": np.asarray(self.parameter).tolist(),
            "states": np.asarray(self.states).tolist(),
            "tangents": np.asarray(self.tangents).tolist(),
            "newton_steps": np.asarray(self.newton_steps).tolist(),
            "real_unstable": opt(self.real_unstable),
            "complex_unstable": opt(self.complex_unstable),
            "stable": opt(self.stable),
            "events": [e.to_dict() for e in self.events],
        }


# --- the solver -------------------------------------------------------------------


class _State(eqx.Module):
    x: Float[Array, " m"]  # the last accepted point (u, p), m = n + 1
    tangent: Float[Array, " m"]
    jac: Float[Array, "n m"]  # [F_u F_p] at x: the corrector's matrix of the next step
    ds: Float[Array, ""]
    num_points: Int[Array, ""]
    num_rejected: Int[Array, ""]
    overshoot: Float[Array, " m"]  # a corrected point past a bound, else equal to x
    at_bound: Bool[Array, ""]
    start: RESULTS  # outcome of the correction of the initial point
    first: Bool[Array, ""]  # the next step corrects the initial point
    points: Float[Array, "K m"]
    tangents: Float[Array, "K m"]
    dets: Float[Array, " K"]
    newton_steps: Int[Array, " K"]
    counts: Int[Array, "K c"] | None  # `linearise`'s stability counts, if it gives them


class _Limits(eqx.Module):
    p_min: Float[Array, ""]
    p_max: Float[Array, ""]
    ds_min: Float[Array, ""]
    ds_max: Float[Array, ""]


def _split(x):
    return x[:-1], x[-1]


class PseudoArclength(eqx.Module):
    """Pseudo-arclength predictor-corrector with step control (module docstring).

    **Fields:**

    - `rtol`, `atol`: tolerances of the corrector's step (max norm over `(u, p)`;
      `atol` also bounds the residual).
    - `max_newton_steps`: corrector iterations before a step is rejected.
    - `contraction`: a chord step that shrinks by less than this factor (in `(0, 1)`)
      makes the corrector form its matrix anew (`correct`).
    - `fast_newton_steps`: a step whose corrector took at most this many iterations
      lets `ds` grow by `growth`.
    - `growth`: step growth factor (> 1).
    - `max_turn`: largest angle (radians, in `(0, pi/2)`) between consecutive
      tangents; a sharper turn rejects the step.
    """

    rtol: float = 1e-10
    atol: float = 1e-12
    max_newton_steps: int = eqx.field(static=True, default=25)
    fast_newton_steps: int = eqx.field(static=True, default=12)
    growth: float = 1.5
    max_turn: float = 0.3
    contraction: float = 0.1

    def __check_init__(self):
        check_positive("rtol", self.rtol)
        check_positive("atol", self.atol)
        check_count("max_newton_steps", self.max_newton_steps, "Newton steps")
        check_count("fast_newton_steps", self.fast_newton_steps, "Newton steps")
        if not 0.0 < self.contraction < 1.0:
            raise ValueError(f"`contraction` must lie in (0, 1), got {self.contraction}.")
        if not self.growth > 1.0:
            raise ValueError(f"`growth` must be > 1 (a step growth factor), got {self.growth}.")
        if not 0.0 < self.max_turn < 0.5 * math.pi:
            raise ValueError(
                f"`max_turn` must lie in (0, pi/2) radians, got {self.max_turn}: larger "
                "turns cannot be told from a reversal of the tangent."
            )

    def correct(self, problem, guess, normal, offset, args, jac=None, contraction=None,
                reference=None):
        """Chord Newton on `F(x) = 0`, `<normal, x> = offset` with the matrix `[[jac],
        [normal^T]]`, `jac` the `[F_u F_p]` of a nearby point (default: at `guess`;
        Allgower & Georg, sec. 2.3; Deuflhard, *Newton Methods*, 2004, sec. 2.1.4): an
        iteration costs one residual. The matrix is formed anew at the iterate (a Newton
        step) after a step that shrinks by less than `contraction` (default the
        solver's; 0: Newton, for the rough start). Stops as `optimistix.Newton` does
        (step within `atol + rtol |x|`, residual within `atol`): `(x, ok, num_steps,
        finite, tangent)`. With a `reference`, `tangent` is the `tangent` at `x`
        oriented by it where it converged, formed by the call that refreshes the matrix
        (one trace of it in the corrector); without, None."""
        want = reference is not None
        reference = reference if want else normal

        def fn(x):
            return jnp.concatenate([problem.residual(*_split(x), args),
                                    (normal @ x - offset)[None]])

        def factor(j):
            return jax.scipy.linalg.lu_factor(jnp.concatenate([j, normal[None, :]], axis=0))

        def cond(c):
            _, _, _, n, done, finite, _ = c
            return ~done & finite & (n < self.max_newton_steps)

        def body(c):
            x, lu, prev, n, _, _, tangent = c
            f = fn(x)
            dx = -jax.scipy.linalg.lu_solve(lu, f)
            y = x + dx
            size = jnp.max(jnp.abs(dx) / (self.atol + self.rtol * jnp.abs(y)))
            finite = jnp.all(jnp.isfinite(f)) & jnp.all(jnp.isfinite(dx))
            done = (size < 1.0) & (jnp.max(jnp.abs(f)) < self.atol)
            slow = finite & ~done & ~(size <= contraction * prev)  # 0 * inf: Newton
            tangent = jax.lax.cond(
                slow | (done & finite) if want else slow,
                lambda: branch_tangent(self, problem, y, reference, args), lambda: tangent)
            lu = jax.lax.cond(slow, lambda: factor(tangent[2]), lambda: lu)
            return y, lu, size, n + 1, done, finite, tangent

        jac = problem.linearise(guess, args)[0] if jac is None else jac
        contraction = self.contraction if contraction is None else contraction
        tangent = jax.tree.map(jnp.zeros_like, jax.eval_shape(
            lambda y: branch_tangent(self, problem, y, reference, args), guess))
        init = (guess, factor(jac), jnp.asarray(jnp.inf, guess.dtype), jnp.array(0),
                jnp.array(False), jnp.array(True), tangent)
        x, _, _, steps, done, finite, tangent = jax.lax.while_loop(cond, body, init)
        finite = finite & jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(fn(x)))
        return x, done & finite, steps, finite, tangent if want else None

    def tangent(self, problem, x, reference, args):
        """The unit null vector of `[F_u F_p]` at `x` oriented by `reference`, `det [[F_u,
        F_p], [t^T]]`, `[F_u F_p]` and the counts of `problem.linearise`."""
        jac, counts = problem.linearise(x, args)
        q, _ = jnp.linalg.qr(jac.T, mode="complete")
        t = q[:, -1]
        t = jnp.where(t @ reference < 0, -t, t)
        sign, logdet = jnp.linalg.slogdet(jnp.concatenate([jac, t[None, :]], axis=0))
        return t, sign * jnp.exp(logdet), jac, counts

    def point_at(self, problem, guess, normal, offset, reference, args):
        """The corrected point on `<normal, y> = offset`, its tangent, determinant and
        counts."""
        jac = branch_tangent(self, problem, guess, reference, args)[2]
        y, ok, _, _, (ty, det, _, counts) = correct_on_hyperplane(
            self, problem, guess, normal, offset, args, jac, reference=reference)
        return y, ok, ty, det, counts

    def init(self, problem, x0, args, direction, ds, max_points: int) -> _State:
        """The state before the first step, which corrects `x0` on `p = x0[-1]` (by
        Newton: the corrector's matrix at `x0`) and orients its tangent by `direction`:
        one trace of the step serves it and the branch."""
        m = x0.shape[0]
        t = jnp.zeros(m, x0.dtype).at[-1].set(direction)
        _, _, jac, counts = branch_tangent(self, problem, x0, t, args)
        return _State(
            x=x0,
            tangent=t,
            jac=jac,
            ds=jnp.asarray(ds, x0.dtype),
            num_points=jnp.array(0),
            num_rejected=jnp.array(0),
            overshoot=x0,
            at_bound=jnp.array(False),
            start=RESULTS.successful,
            first=jnp.array(True),
            points=jnp.zeros((max_points, m), x0.dtype),
            tangents=jnp.zeros((max_points, m), x0.dtype),
            dets=jnp.zeros(max_points, x0.dtype),
            newton_steps=jnp.zeros(max_points, int),
            counts=None if counts is None else
            jnp.zeros((max_points,) + counts.shape, counts.dtype),
        )

    def step(self, problem, state: _State, args, limits: _Limits) -> _State:
        x, t, ds, first = state.x, state.tangent, state.ds, state.first
        e_p = jnp.zeros_like(x).at[-1].set(1.0)
        # After an attempt that landed past a bound, this attempt solves on the bound
        # (from the secant between the last point and the overshoot) instead; the first
        # corrects the initial point on its own parameter, by Newton.
        to_bound = ~first & (state.overshoot[-1] != x[-1])
        bound = jnp.where(state.overshoot[-1] > limits.p_max, limits.p_max, limits.p_min)
        frac = (bound - x[-1]) / jnp.where(to_bound, state.overshoot[-1] - x[-1], 1.0)
        pred = jnp.where(first, x, x + ds * t)
        guess = jnp.where(to_bound, x + frac * (state.overshoot - x), pred)
        normal = jnp.where(to_bound | first, e_p, t)
        offset = jnp.where(to_bound, bound, jnp.where(first, x[-1], t @ pred))
        y, ok, steps, finite, (ty, det, jac, counts) = correct_on_hyperplane(
            self, problem, guess, normal, offset, args, state.jac,
            jnp.where(first, 0.0, jnp.asarray(self.contraction, x.dtype)), t)
        start = RESULTS.where(first, RESULTS.where(ok, RESULTS.successful, RESULTS.where(
            finite, RESULTS.singular_jacobian, RESULTS.nonfinite)), state.start)
        # a corrector that moved farther than the step has jumped to another branch
        ok = ok & (first | ((ty @ t >= math.cos(self.max_turn))
                            & (jnp.linalg.norm(y - guess) <= ds)))
        outside = ok & ~first & ~to_bound & ((y[-1] > limits.p_max) | (y[-1] < limits.p_min))
        accept = ok & ~outside
        rejected = ~ok & ~first

        k = state.num_points
        fast = steps <= self.fast_newton_steps
        ds_next = jnp.where(
            accept & ~first, jnp.where(fast, jnp.minimum(ds * self.growth, limits.ds_max), ds),
            jnp.where(rejected, 0.5 * ds, ds),
        )

        def put(buf, value):
            return jnp.where(accept, buf.at[k].set(value), buf)

        return _State(
            x=jnp.where(accept, y, x),
            tangent=jnp.where(accept, ty, t),
            jac=jnp.where(accept, jac, state.jac),
            ds=ds_next,
            num_points=k + accept.astype(k.dtype),
            num_rejected=state.num_rejected + rejected.astype(k.dtype),
            overshoot=jnp.where(outside, y, jnp.where(accept, y, x)),
            at_bound=accept & to_bound,
            start=start,
            first=jnp.array(False),
            points=put(state.points, y),
            tangents=put(state.tangents, ty),
            dets=put(state.dets, det),
            newton_steps=put(state.newton_steps, steps),
            counts=None if counts is None else put(state.counts, counts),
        )

    def terminate(self, state: _State, limits: _Limits, max_points: int):
        result = RESULTS.where(state.ds < limits.ds_min, RESULTS.step_size_too_small,
                               RESULTS.successful)
        result = RESULTS.where(state.num_points >= max_points, RESULTS.max_steps_reached, result)
        result = RESULTS.where(state.at_bound, RESULTS.left_parameter_range, result)
        result = RESULTS.where(state.start != RESULTS.successful, state.start, result)
        return result != RESULTS.successful, result


# The corrector and the tangent as nested programs, so that `init`, `step` and
# `point_at` share one trace of each.
@_program_store.stored
def correct_on_hyperplane(solver, problem, guess, normal, offset, args, jac=None,
                          contraction=None, reference=None):
    return solver.correct(problem, guess, normal, offset, args, jac, contraction, reference)


@_program_store.stored
def branch_tangent(solver, problem, x, reference, args):
    return solver.tangent(problem, x, reference, args)


@_program_store.stored
def _run(solver: PseudoArclength, problem, x0, args, direction, limits, ds, max_points: int):
    state = solver.init(problem, x0, args, direction, ds, max_points)
    done, result = solver.terminate(state, limits, max_points)

    def cond(carry):
        return ~carry[1]

    def body(carry):
        state, _, _ = carry
        state = solver.step(problem, state, args, limits)
        done, result = solver.terminate(state, limits, max_points)
        return state, done, result

    state, _, result = jax.lax.while_loop(cond, body, (state, done, result))
    return state, result, state.start == RESULTS.successful


@_program_store.stored
def _point_at(solver, problem, guess, normal, offset, reference, args):
    return solver.point_at(problem, guess, normal, offset, reference, args)


# --- events (host side) -----------------------------------------------------------


def _locate_root(fun, f_lo, f_hi, tol, max_iter=60):
    """Illinois (regula falsi) on `[0, 1]` for a sign change of `fun` (None where it
    cannot be evaluated: a bisection step); returns the iterate of smallest `|fun|`."""
    lo, hi = 0.0, 1.0
    best = (abs(f_lo), lo) if abs(f_lo) <= abs(f_hi) else (abs(f_hi), hi)
    side = 0
    for _ in range(max_iter):
        s = hi - f_hi * (hi - lo) / (f_hi - f_lo)
        if not lo < s < hi:
            s = 0.5 * (lo + hi)
        f = fun(s)
        if f is None:
            s = 0.5 * (lo + hi)
            f = fun(s)
            if f is None:
                break
        best = min(best, (abs(f), s))
        if f == 0.0:
            break
        if np.sign(f) == np.sign(f_hi):
            hi, f_hi = s, f
            if side == -1:
                f_lo *= 0.5
            side = -1
        else:
            lo, f_lo = s, f
            if side == 1:
                f_hi *= 0.5
            side = 1
        if hi - lo <= tol:
            break
    return best[1]


def _stability_events(counts_at, c_lo, c_hi, tol):
    """All changes of the counts on `[0, 1]` by bisection: `[(s, before, after)]`."""
    s_hi = 1.0
    out = []
    lo, c_a = 0.0, c_lo
    while c_a != c_hi and len(out) < 8:
        a, b = lo, s_hi
        c_b = c_hi
        while b - a > tol:
            mid = 0.5 * (a + b)
            c_mid = counts_at(mid)
            if c_mid is None:
                break
            if c_mid == c_a:
                a = mid
            else:
                b, c_b = mid, c_mid
        out.append((0.5 * (a + b), c_a, c_b))
        if b >= s_hi:
            break
        lo, c_a = b, c_b
    return out


def _events(solver, problem, args, points, tangents, dets, counts, onset):
    events = []
    n = points.shape[1] - 1

    for k in range(points.shape[0] - 1):
        # Local parametrisation (PITCON): the coordinate `i` that changes most is fixed
        # at `x_k[i] + sigma chord[i]`; unlike hyperplanes normal to the chord, these do
        # not cut a branch crossing this one at a branch point.
        x0 = points[k]
        chord = points[k + 1] - x0
        i = int(np.argmax(np.abs(chord)))
        normal = np.zeros_like(x0)
        normal[i] = 1.0
        size = float(np.linalg.norm(chord))

        def at(sigma, x0=x0, chord=chord, i=i, normal=normal, size=size, k=k):
            guess = x0 + sigma * chord
            y, ok, t, det, c = _point_at(solver, problem, guess, normal, guess[i],
                                         tangents[k], args)
            y = np.asarray(y)
            ok = bool(ok) and float(np.linalg.norm(y - guess)) <= size
            c = c if c is None else tuple(int(v) for v in np.asarray(c))
            return y, ok, np.asarray(t), float(det), c

        found = []
        tests = (
            ("fold", tangents[k, -1], tangents[k + 1, -1], lambda t, det: t[-1]),
            ("branch_point", dets[k], dets[k + 1], lambda t, det: det),
        )
        for name, f0, f1, test in tests:
            if f0 == 0.0 or f1 == 0.0 or np.sign(f0) == np.sign(f1):
                continue

            def fun(sigma, test=test, at=at):
                _, ok, t, det, _ = at(sigma)
                return float(test(t, det)) if ok else None

            found.append((_locate_root(fun, float(f0), float(f1), 1e-13), name))
        if counts is not None and counts[k] != counts[k + 1]:

            def counts_at(sigma, at=at):
                y, ok, _, _, c = at(sigma)
                if not ok:
                    return None
                return c or tuple(int(v) for v in problem.stability(y[:n], y[-1]))

            for sigma, before, after in _stability_events(
                counts_at, counts[k], counts[k + 1], 1e-10
            ):
                found.append((sigma, problem.stability_event(before, after, onset)))
        for sigma, name in sorted(found, key=lambda f: f[0]):
            y, *_ = at(sigma)
            events.append(BranchEvent(index=k, parameter=float(y[-1]), state=y[:n], name=name))
    return tuple(events)


# --- the public entry -------------------------------------------------------------


@with_throw
def continuation(
    problem: AbstractContinuationProblem,
    u0,
    p0,
    *,
    ds: float,
    p_min: float,
    p_max: float,
    ds_min: float | None = None,
    ds_max: float | None = None,
    max_points: int = 200,
    direction: int = 1,
    args=None,
    solver: PseudoArclength | None = None,
    onset: str = "hopf",
) -> Branch:
    """Follow the branch of `problem.residual(u, p, args) = 0` through `(u0, p0)`.

    `u0` is first corrected at fixed `p0` (Newton), then the branch is followed by
    pseudo-arclength continuation (module docstring) in the direction of
    increasing `p` (`direction=+1`) or decreasing `p` (`-1`), through folds, until
    it leaves `[p_min, p_max]` (the last point lies on the bound), the step size
    falls below `ds_min`, or `max_points` points are found.

    **Arguments:**

    - `problem`: an `AbstractContinuationProblem`.
    - `u0`: `(n,)` initial state (near the branch); `p0`: initial parameter.
    - `ds`: initial arclength step, in the units of `(u, p)` (Euclidean norm).
    - `p_min`, `p_max`: the parameter range (`p_min <= p0 <= p_max`).
    - `ds_min`: smallest step (default `1e-6 ds`); `ds_max`: largest (default `10 ds`).
    - `max_points`: most points on the branch, the initial one included.
    - `direction`: `+1` or `-1`, the initial sense of `p`.
    - `args`: passed to `residual`.
    - `solver`: a `PseudoArclength` (tolerances, step control); default one.
    - `onset`: the `EVENTS` name of an increase of the complex unstable count:
      `"hopf"` (default), `"coupled_mode_flutter"` or `"coalescence_flutter"`.

    **Returns:** a `Branch`; `branch.result` says why it stopped (never
    `successful`: a continuation always ends at a limit): `left_parameter_range`
    when it reached a bound, `max_steps_reached` at `max_points`,
    `step_size_too_small` when the corrector kept failing (the branch ends, or
    turns too sharply), `singular_jacobian` or `nonfinite` when the correction of
    the start failed (no point then).

    **Raises:** `ValueError` naming the argument for a bad shape, a non-finite or
    non-positive step, an empty range, `p0` outside it, or a bad `direction`.
    """
    if not isinstance(problem, AbstractContinuationProblem):
        raise ValueError(
            f"`problem` must be an AbstractContinuationProblem, got {type(problem).__name__}: "
            "subclass it and implement `residual` and `stability`."
        )
    # host-side NumPy bookkeeping: no eager compiled programs
    u0 = np.asarray(u0)
    if u0.ndim != 1 or u0.size == 0:
        raise ValueError(f"`u0` must be a non-empty 1-D state, got shape {u0.shape}.")
    if not np.issubdtype(u0.dtype, np.floating):
        u0 = u0.astype(float)
    u0 = u0.astype(jax.dtypes.canonicalize_dtype(u0.dtype))
    check_finite("u0", u0)
    check_finite("p0", p0)
    check_positive("ds", ds)
    ds = float(ds)
    ds_min = 1e-6 * ds if ds_min is None else ds_min
    ds_max = 10.0 * ds if ds_max is None else ds_max
    check_positive("ds_min", ds_min)
    check_positive("ds_max", ds_max)
    if not ds_min <= ds <= ds_max:
        raise ValueError(
            f"need ds_min <= ds <= ds_max, got ds_min={ds_min}, ds={ds}, ds_max={ds_max}: "
            "pass a `ds` inside [ds_min, ds_max]."
        )
    check_finite("p_min", p_min)
    check_finite("p_max", p_max)
    if not p_min < p_max:
        raise ValueError(f"`p_min` ({p_min}) must be below `p_max` ({p_max}).")
    if not p_min <= float(p0) <= p_max:
        raise ValueError(f"`p0` ({float(p0)}) must lie in [p_min, p_max] = [{p_min}, {p_max}].")
    max_points = check_count("max_points", max_points, "points on the branch")
    if max_points < 2:
        raise ValueError("`max_points` must be at least 2 (the start and one step).")
    if direction not in (1, -1):
        raise ValueError(f"`direction` must be +1 or -1, got {direction!r}.")
    if onset not in ONSET_KINDS:
        raise ValueError(f"`onset` must be one of {ONSET_KINDS}, got {onset!r}.")
    solver = PseudoArclength() if solver is None else solver
    if not isinstance(solver, PseudoArclength):
        raise ValueError(f"`solver` must be a PseudoArclength, got {type(solver).__name__}.")

    dtype = u0.dtype
    x0 = np.concatenate([u0, np.asarray(p0, dtype)[None]])
    limits = _Limits(*(np.asarray(v, dtype) for v in (p_min, p_max, ds_min, ds_max)))
    state, result, started = _run(solver, problem, x0, args, np.asarray(direction, dtype),
                                  limits, np.asarray(ds, dtype), max_points)

    started = bool(started)
    k = int(state.num_points) if started else 0  # a failed start has no point
    points = np.asarray(state.points)[:k]
    tangents = np.asarray(state.tangents)[:k]
    dets = np.asarray(state.dets)[:k]
    n = points.shape[1] - 1
    counts = None
    if started and state.counts is not None:
        counts = [tuple(int(v) for v in c) for c in np.asarray(state.counts)[:k]]
    elif started:
        first = problem.stability(points[0, :n], points[0, -1])
        if first is not None:
            rest = problem.stability_batch(points[1:, :n], points[1:, -1])
            counts = [tuple(int(c) for c in first)] + [tuple(int(c) for c in r) for r in rest]
    events = _events(solver, problem, args, points, tangents, dets, counts, onset) if started \
        else ()
    real = cplx = stable = None
    if counts is not None:
        real, cplx = (np.array([c[i] for c in counts]) for i in (0, 1))
        stable = (real == 0) & (cplx == 0)
    return Branch(
        parameter=points[:, -1],
        states=points[:, :n],
        tangents=tangents,
        newton_steps=np.asarray(state.newton_steps)[:k],
        real_unstable=real,
        complex_unstable=cplx,
        stable=stable,
        events=events,
        result=result,
        num_points=k,
        num_rejected=int(state.num_rejected),
    )
