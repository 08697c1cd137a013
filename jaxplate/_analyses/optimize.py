"""Flutter-margin optimization: gradient-based design studies on critical speeds.

The pieces, each usable alone:

- `critical_candidates(design, modes, v_max)`: the critical points of the flat
  state found at the start (`critical_points`: divergence, restabilisation,
  coupled-mode / coalescence flutter, Hopf), the candidates for "the first
  critical speed".
- `critical_speeds(design, modes, candidates)` -> `CriticalSpeeds`: every
  candidate re-solved by Newton at `design` (warm-started from the candidate),
  differentiable in `design` in reverse mode by the adjoint of its defining
  system (implicit differentiation); the smooth first critical speed as a
  Kreisselmeier-Steinhauser aggregate (`ks_aggregate`), the exact minimum, the
  index of the critical candidate, and the re-solved candidates (the warm start of
  the next iterate).
- `optimize(fn, params0, ...)` -> `OptimizationResult`: a projected quasi-Newton
  method (or an optax optimizer) on a user objective of a parameter pytree,
  bounds by projection, inequality and equality constraints by an augmented
  Lagrangian, a per-step history and events (saved as JSON).
- The three studies, on a user parametrisation `design_fn(params) -> Design`:
  `maximize_critical_speed` (at fixed mass), `minimize_mass` (subject to
  `V_crit >= (1 + margin) V_op`), `minimize_cycle_amplitude` (the limit-cycle
  amplitude at an operating speed, `limit_cycle_function`).

The aggregate (Kreisselmeier and Steinhauser 1979; Martins and Poon 2005, eq. 1)
of the candidate speeds `V_i`, with a reference speed `V_ref` and `rho > 0`:

    V_KS = -(V_ref / rho) log sum_i exp(-rho V_i / V_ref),

is smooth where the minimum is not (a mode switch: the critical candidate changes)
and bounds it from below: `min V_i - V_ref log(n) / rho <= V_KS <= min V_i`
(the sum holds the minimum's term, and at most `n` terms each `<= 1` after
factoring it out). `V_ref` is held fixed through a study (the first iterate's
minimum) so that the objective is one function of the design.

The optimizer works on scaled variables `z`: a bounded variable is mapped to
`[0, 1]` by `z = (x - lo) / (hi - lo)` and projected back onto its box after each
optax update (projection, not a smooth reparametrisation: the bounds are reached
exactly, and the stopping rule measures the projected gradient); an unbounded one
is divided by its starting magnitude. Constraints `g(x) >= 0` and `c(x) = 0` enter
the augmented Lagrangian (Nocedal and Wright 2006, eqs. 17.36 and 17.65)

    L_A = f - lam c + (mu / 2) c^2 + sum_i psi(g_i, nu_i, mu),
    psi(g, nu, mu) = -nu g + (mu / 2) g^2   if g <= nu / mu,   -nu^2 / (2 mu) otherwise,

minimised (the inner loop) by projected quasi-Newton steps (`_quasi_newton`: the
model `B + mu J^T J`, damped BFGS for `B`, an Armijo backtracking search along the
projection arc; Bertsekas 1982; Nocedal and Wright 2006, procedure 18.2) or by
optax updates; between inner loops the multipliers are
updated, `lam <- lam - mu c`, `nu <- max(0, nu - mu g)` (a nearly active
inequality whose multiplier this drops to zero gets the least-squares estimate
from stationarity instead), when the violation is below a threshold `eta` that
then tightens (`eta <- eta / mu^0.9`); otherwise the
penalty `mu` is multiplied by `penalty_growth` and `eta = mu^-0.1` (Conn, Gould and
Toint 1991, the LANCELOT update). The
stopping rule: the infinity norm of the projected gradient of `L_A` in `z`,
`|z - P(z - grad L_A)|`, at most `gtol`, and the largest constraint violation at
most `ctol`; otherwise `max_steps` evaluations (with the Jacobian).
"""

from __future__ import annotations

import json
import math
import pathlib
import sys
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Float

from .._models.design import Design, build
from .._solution import RESULTS, result_name
from .critical import CriticalPoint, critical_points, solve_critical_point

STUDIES = ("max_critical_speed", "min_mass", "min_cycle_amplitude")


# ---------------------------------------------------------------------------
# Differentiable flutter-margin quantities


def ks_aggregate(values, rho: float = 50.0, v_ref=None) -> Float[Array, ""]:
    """Smooth lower bound of `min(values)`: `-(v_ref/rho) log sum exp(-rho v / v_ref)`.

    Kreisselmeier and Steinhauser (1979); Martins and Poon (2005), eq. 1. Within
    `v_ref log(n) / rho` below the minimum of `n` values (module docstring).

    **Arguments:** `values` (a 1-D array), `rho` (> 0; larger is closer to the
    minimum and less smooth), `v_ref` (the scale of the values; default the
    minimum, held constant: `jax.lax.stop_gradient`).

    **Returns:** the aggregate, a scalar (differentiable in `values`).

    **Raises:** `ValueError` for an empty `values` or a non-positive `rho`.
    """
    values = jnp.asarray(values)
    if values.ndim != 1 or values.shape[0] == 0:
        raise ValueError(f"`values` must be a non-empty 1-D array, got shape {values.shape}.")
    if not (isinstance(rho, int | float) and rho > 0):
        raise ValueError(f"`rho` must be a positive number (e.g. 50), got {rho!r}.")
    if v_ref is None:
        v_ref = jax.lax.stop_gradient(jnp.min(values))
    v_ref = jnp.asarray(v_ref, values.dtype)
    return -(v_ref / rho) * jax.nn.logsumexp(-rho * values / v_ref)


class CriticalSpeeds(eqx.Module):
    """The candidate critical speeds of a design and their aggregates.

    **Fields:**

    - `speeds`: `(n,)` speeds of the candidates, m/s (differentiable).
    - `ks`: the KS aggregate of `speeds` (`ks_aggregate`), m/s (differentiable).
    - `minimum`: the exact first critical speed `min(speeds)` (differentiable
      except where two candidates are equal).
    - `index`: the index of the critical candidate (argmin).
    - `bound`: `v_ref log(n) / rho`, the largest gap `minimum - ks`.
    - `candidates`: the re-solved `CriticalPoint`s (the next warm start); one
      whose Newton solve failed keeps its previous point and speed (held constant).
    - `converged`: `(n,)` whether each candidate was followed (Newton converged
      on the candidate's own branch, MAC >= 0.5). The studies drop a candidate
      that was not (with an event), or stop with `LostCandidate` when it was the
      critical one.
    """

    speeds: Float[Array, " n"]
    ks: Float[Array, ""]
    minimum: Float[Array, ""]
    index: Array
    bound: Float[Array, ""]
    candidates: tuple
    converged: Array


def critical_candidates(
    design: Design,
    modes,
    v_max: float | None = None,
    *,
    v_min: float = 0.0,
    num: int = 81,
    kinds: tuple[str, ...] | None = None,
) -> tuple[CriticalPoint, ...]:
    """The converged critical points of `design` on `[v_min, v_max]`: the candidates
    whose smallest speed is the first critical speed.

    **Arguments:**

    - `design`, `modes`: as `build`.
    - `v_max`: top of the speed range, m/s; default twice the first divergence
      speed (a model with divergence; required otherwise, e.g. piston theory).
    - `v_min`, `num`: as `stability_map`.
    - `kinds`: keep only these kinds (`"divergence"`, `"coupled_mode_flutter"`,
      `"hopf"`, `"coalescence_flutter"`); default all.

    **Returns:** a tuple of converged `CriticalPoint`s in ascending speed.

    **Raises:** `ValueError` for a design in vacuo, a missing `v_max` where no
    divergence speed exists, or no converged critical point in the range.
    """
    if not isinstance(design, Design):
        raise ValueError(f"`design` must be a jaxplate.Design, got {type(design).__name__}.")
    if design.fluid is None:
        raise ValueError(
            "`design` is in vacuo (fluid=None): it has no critical speed; give it a fluid "
            "(jaxplate.PotentialFlow(), jaxplate.PistonTheory(mach=...))."
        )
    model = build(design, modes)
    if v_max is None:
        speeds = np.asarray(model.divergence_speeds(), float) if model.conservative else []
        if len(speeds) == 0 or not np.isfinite(speeds[0]):
            raise ValueError(
                "`v_max` is needed for this model (no divergence speed to scale the "
                "range by): pass the top of the speed range in m/s."
            )
        v_max = 2.0 * float(speeds[0])
    points = [p for _, p in critical_points(model, v_max, v_min=v_min, num=num)
              if p is not None and bool(p.converged)]
    if kinds is not None:
        points = [p for p in points if p.kind in kinds]
    if not points:
        raise ValueError(
            f"no converged critical point of kinds {kinds or 'any'} on [{v_min}, {v_max}] "
            "m/s: raise `v_max` (or `num`)."
        )
    return tuple(sorted(points, key=lambda p: float(p.speed)))


def critical_speeds(
    design: Design, modes, candidates, *, rho: float = 50.0, v_ref=None
) -> CriticalSpeeds:
    """Every candidate re-solved by Newton at `design`, and the first critical speed.

    Each candidate is the start of Newton on its own defining system
    (`solve_critical_point` with the candidate's kind, speed and frequency), so a
    candidate follows its own branch as the design changes (a point whose new
    mode shape does not match the candidate's, MAC < 0.5, is re-solved from the
    exact divergence speed, or the eigenvalue at the candidate's speed, whose
    shape does: `_follow`; Newton's start can jump to
    a crossing branch); the speeds are
    differentiable in `design` in reverse mode (`jax.grad`, `jax.jacrev`,
    `eqx.filter_grad`; a `jax.custom_vjp` whose backward pass is the compiled
    adjoint of the defining system, as `jaxplate.elasticities`), eagerly (not
    under `jax.jit`, nor forward mode: the solve runs on the host).

    **Arguments:**

    - `design`, `modes`: as `build`.
    - `candidates`: `CriticalPoint`s (`critical_candidates`, or the `candidates`
      of the previous iterate's `CriticalSpeeds`).
    - `rho`, `v_ref`: of `ks_aggregate`; `v_ref` defaults to the smallest speed of
      the candidates as given (a constant: pass the same `v_ref` through a study).

    **Returns:** a `CriticalSpeeds`.

    **Raises:** `ValueError` for no candidates or candidates that are not
    `CriticalPoint`s.
    """
    candidates = tuple(candidates)
    if not candidates or not all(isinstance(p, CriticalPoint) for p in candidates):
        raise ValueError(
            "`candidates` must be a non-empty sequence of CriticalPoints (from "
            "jaxplate.critical_candidates)."
        )
    if v_ref is None:
        v_ref = min(float(p.speed) for p in candidates)
    model = build(jax.lax.stop_gradient(design), modes)
    boxes = [{} for _ in candidates]
    speeds = [_speed(design, modes, model, p, box, candidates[:i] + candidates[i + 1:])
              for i, (p, box) in enumerate(zip(candidates, boxes))]
    new = [box["point"] for box in boxes]
    converged = [bool(q.converged) for q in new]
    # A candidate Newton lost keeps its last point (speed held, no gradient): the
    # caller decides whether it matters (`converged`).
    new = [q if ok else eqx.tree_at(lambda x: x.speed, p, jax.lax.stop_gradient(p.speed))
           for p, q, ok in zip(candidates, new, converged)]
    speeds = jnp.stack(speeds)
    n = speeds.shape[0]
    return CriticalSpeeds(
        speeds=speeds,
        ks=ks_aggregate(speeds, rho, v_ref),
        minimum=jnp.min(speeds),
        index=jnp.argmin(jax.lax.stop_gradient(speeds)),
        bound=jnp.asarray(float(v_ref) * math.log(n) / rho),
        candidates=tuple(new),
        converged=jnp.asarray(converged),
    )


def _mac(x, y) -> float:
    """Modal assurance criterion `|x^H y|^2 / (|x|^2 |y|^2)` of two mode shapes."""
    x, y = np.asarray(jax.lax.stop_gradient(x)), np.asarray(jax.lax.stop_gradient(y))
    return float(abs(np.vdot(x, y)) ** 2 / (np.vdot(x, x).real * np.vdot(y, y).real))


def _follow(model, p: CriticalPoint, others=()) -> CriticalPoint:
    """`p` re-solved on `model`, on its own branch.

    Newton from `p`'s speed (and frequency) may land on a neighbouring root when two
    critical points are close (two divergence speeds of decoupled mode groups
    crossing, two flutter points of different mode pairs, or two of the same mode
    group whose shapes differ little: MAC 0.8-0.98 between the flutter points of a
    piston panel's chordwise modes). The new point's mode shape must match `p`'s
    (MAC >= 0.5) at least as well as it matches each of the `others` (the other
    candidates followed, at the last iterate). A point that does not is re-solved: for
    divergence from each exact divergence speed of `model`, nearest first; for
    flutter, coalescence and Hopf from the eigenvalues of `model` at `p`'s speed
    whose mode shapes (the displacement part of the eigenvector) match `p`'s,
    best match first, with the eigenvalue's frequency as the guess. The first
    re-solved point whose shape matches is kept. When none does, the result has
    `converged=False` (the candidate is lost, or has disappeared: its flutter
    interval closed).
    """
    def solve(v, f):
        try:
            return solve_critical_point(model, p.kind, v, f)
        except ValueError:  # a zero frequency guess for a flutter kind
            return None
        except eqx.EquinoxRuntimeError:
            # a start from which Newton met a non-finite linear solve (critical.py's
            # polish from a failed iterate): no point from this start
            return None

    w = float(p.frequency)
    q = solve(float(p.speed), w if w > 0 else 0.0)
    def matches(r):
        if r is None or not bool(r.converged):
            return False
        m = _mac(r.mode_shape, p.mode_shape)
        return m >= 0.5 and all(m >= _mac(r.mode_shape, o.mode_shape) for o in others)

    if matches(q):
        return q
    if p.kind == "divergence":
        exact = np.asarray(jax.lax.stop_gradient(model.divergence_speeds()), float)
        starts = [(float(v), 0.0) for v in
                  sorted(exact[np.isfinite(exact)], key=lambda v: abs(v - float(p.speed)))]
    else:
        lam, vec = model.system().eigenpairs(float(p.speed))
        lam, vec = np.asarray(lam), np.asarray(vec)
        n = p.mode_shape.shape[0]
        pairs = [(_mac(vec[:n, k], p.mode_shape), float(abs(lam[k].imag)))
                 for k in range(lam.size) if lam[k].imag > 0]
        starts = [(float(p.speed), f) for m, f in sorted(pairs, reverse=True) if m >= 0.5]
    for v, f in starts:
        r = solve(v, f)
        if matches(r):
            return r
    # Newton's answer lies on another branch (or failed): the candidate is lost
    if q is None:
        return eqx.tree_at(lambda x: x.result, p, RESULTS.nonfinite)
    if bool(q.converged):
        return eqx.tree_at(lambda x: x.result, q, RESULTS.other_branch)
    return q


def parametrize(design, paths) -> tuple[Callable, dict]:
    """`(design_fn, params0)` for the leaves of `design` named by attribute paths.

    `design_fn(params)` sets each named leaf of `design` (`"plate.h"`,
    `"fluid.rho"`, `"inplane_loads[1]"` for one entry of a vector leaf, as
    `design_grid`) to `params[path]` with `eqx.tree_at`; `params0` holds their
    current values.

    **Raises:** `ValueError` for a path that is not a real array leaf (as
    `design_grid`).
    """
    from .sweep import _resolve

    getters = {p: _resolve(design, p) for p in paths}
    params0 = {}
    for p, (get, index) in getters.items():
        leaf = get(design)
        params0[p] = jnp.asarray(leaf if index is None else leaf[index])

    def design_fn(params):
        d = design
        for p, (get, index) in getters.items():
            if index is None:
                d = eqx.tree_at(get, d, jnp.asarray(params[p], get(d).dtype))
            else:
                d = eqx.tree_at(get, d, get(d).at[index].set(params[p]))
        return d

    return design_fn, params0


def _speed(design, modes, model, p, box, others=()):
    """The speed of candidate `p` re-solved at `design`, with its derivative by the
    compiled gradient of the Newton solve (`sensitivity.speed_and_gradient`). The re-solved point
    goes to `box["point"]`; a point Newton lost keeps `p`'s speed, with zero
    derivative."""
    from .sensitivity import speed_and_gradient

    dynamic, static = eqx.partition(design, eqx.is_inexact_array)

    def solve():
        if "point" not in box:
            box["point"] = _follow(model, p, others)
        return box["point"]

    @jax.custom_vjp
    def speed(dyn):
        q = solve()
        return jnp.asarray(q.speed if bool(q.converged) else p.speed)

    def fwd(dyn):
        q = solve()
        d = eqx.combine(dyn, static)
        if bool(q.converged):
            v, grads = speed_and_gradient(q, d, modes)
            grads = eqx.filter(grads, eqx.is_inexact_array)
        else:
            v = p.speed
            grads = jax.tree.map(jnp.zeros_like, dyn)
        return jnp.asarray(q.speed if bool(q.converged) else v), grads

    def bwd(grads, g):
        return (jax.tree.map(lambda x: g * x, grads),)

    speed.defvjp(fwd, bwd)
    return speed(dynamic)


def plate_mass(design: Design) -> Float[Array, ""]:
    """The plate's mass, kg: mean areal mass times `a b` (differentiable)."""
    plate = design.plate
    return plate.mass_per_area * plate.a * plate.b


# ---------------------------------------------------------------------------
# The optimizer


class Evaluation(eqx.Module):
    """What the function handed to `optimize` returns at one iterate.

    **Fields:** `objective` (scalar, minimised), `inequality` (`(m,)` array, `>= 0`
    feasible, or None), `equality` (`(p,)` array, `= 0` feasible, or None),
    `state` (any pytree carried to the next call, e.g. the warm-start candidates),
    `info` (dict of scalars recorded in the history, e.g. `"index"`, the critical
    candidate: a change between iterations is reported as a mode switch),
    `events` (a tuple of dicts, e.g. a candidate dropped because its critical
    point disappeared; collected with their step in `OptimizationResult.events`).
    """

    objective: Float[Array, ""]
    inequality: Float[Array, " m"] | None = None
    equality: Float[Array, " p"] | None = None
    state: object = None
    info: dict = eqx.field(default_factory=dict)
    events: tuple = ()


class OptimizationResult(eqx.Module):
    """The outcome of `optimize`.

    **Fields:**

    - `params`, `initial_params`: the final and the starting parameters.
    - `design`, `initial_design`: `design_fn` of them (None without `design_fn`).
    - `objective`: the final objective (as minimised; a study that maximises
      reports the maximised quantity in `history`).
    - `inequality`, `equality`: the final constraint values (or None).
    - `multipliers`: the final multipliers `{"inequality", "equality"}`.
    - `history`: dict of per-step lists: `step`, `objective`, `lagrangian`,
      `inequality`, `equality`, `violation`, `gradient_norm` (projected, scaled
      variables), `penalty`, `params` (by name), `info` entries (e.g. `index`).
    - `mode_switches`: list of `{"step", "from", "to"}` where `info["index"]`
      changed between steps.
    - `num_steps`: the iterates in `history` (accepted steps and the start).
    - `num_evaluations`: evaluations of `fn` with its Jacobian (line-search trials
      included; what `max_steps` caps).
    - `result`: `RESULTS.successful` (stopping rule met),
      `RESULTS.max_steps_reached`, or `RESULTS.step_size_too_small` (the
      quasi-Newton line search found no decrease even along the gradient: the
      values are at their rounding level, or a study's critical candidate
      disappears within 1e-6 of the iterate: an event `"critical_lost"` says so).
    - `state`: the last state (e.g. the re-solved candidates).
    - `events`: the `Evaluation.events` of the iterates, each with its `step`.
    """

    params: object
    initial_params: object
    design: object
    initial_design: object
    objective: Float[Array, ""]
    inequality: object
    equality: object
    multipliers: dict
    history: dict
    mode_switches: list
    num_steps: int = eqx.field(static=True)
    num_evaluations: int = eqx.field(static=True)
    result: RESULTS
    state: object = None
    events: list = eqx.field(default_factory=list)

    def to_dict(self) -> dict:
        """Plain-Python form for JSON: result, steps, switches, history, params."""
        return {
            "result": result_name(self.result),
            "num_steps": self.num_steps,
            "num_evaluations": self.num_evaluations,
            "events": self.events,
            "objective": float(self.objective),
            "params": _named(self.params),
            "initial_params": _named(self.initial_params),
            "mode_switches": self.mode_switches,
            "history": self.history,
        }

    def save_history(self, path) -> pathlib.Path:
        """Write `to_dict()` as JSON to `path`; returns the path."""
        path = pathlib.Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=1))
        return path


def _named(params) -> dict:
    """`{name: float or list}` of a parameter pytree (dict keys joined by '.')."""
    leaves, _ = jax.tree_util.tree_flatten_with_path(params)
    out = {}
    for path, leaf in leaves:
        name = ".".join(str(getattr(k, "key", getattr(k, "idx", k))) for k in path) or "x"
        a = np.asarray(jax.lax.stop_gradient(leaf), float)
        out[name] = float(a) if a.ndim == 0 else a.tolist()
    return out


def _flat_bounds(params0, bounds):
    """Flat `lo`, `hi` (infinite where unbounded) from `{name: (lo, hi)}`."""
    flat0, unravel = ravel_pytree(params0)
    lo = np.full(flat0.shape, -np.inf)
    hi = np.full(flat0.shape, np.inf)
    if bounds is None:
        return np.asarray(flat0, float), unravel, lo, hi
    if not isinstance(bounds, dict) or not isinstance(params0, dict):
        raise ValueError(
            "`bounds` must be a dict {name: (lo, hi)} over the keys of a dict `params0`, "
            f"got {type(bounds).__name__} for {type(params0).__name__} params."
        )
    offset = 0
    sizes = {}
    for k in sorted(params0):  # ravel_pytree flattens dicts in sorted key order
        sizes[k] = (offset, int(np.size(params0[k])))
        offset += sizes[k][1]
    for k, pair in bounds.items():
        if k not in params0:
            raise ValueError(
                f"`bounds` names {k!r}, which is not a parameter; the parameters are "
                f"{sorted(params0)}."
            )
        try:
            lk, hk = (float(v) for v in pair)
        except (TypeError, ValueError):
            raise ValueError(f"`bounds[{k!r}]` must be a pair (lo, hi), got {pair!r}.") from None
        if not lk < hk:
            raise ValueError(f"`bounds[{k!r}]` must have lo < hi, got {pair!r}.")
        i, n = sizes[k]
        lo[i:i + n], hi[i:i + n] = lk, hk
    x0 = np.asarray(flat0, float)
    bad = (x0 < lo) | (x0 > hi)
    if np.any(bad):
        raise ValueError(
            "`params0` must lie within `bounds`: move the start inside or widen the bounds "
            f"(flat entries {np.flatnonzero(bad).tolist()} are outside)."
        )
    return x0, unravel, lo, hi


def _least_squares_multipliers(jac, g, c, lam, nu, eta, z, z_lo, z_hi):
    """Multipliers of the nearly active constraints by least squares.

    The first-order update `nu - mu g` of an inequality that ends a subproblem just
    feasible (`0 < g <= eta`, an inexact subproblem solution) drops its multiplier to
    zero, and the next subproblem ignores the constraint. For the constraints with
    `g <= eta` and the equalities, the multipliers that best satisfy stationarity,
    `min |grad f - J^T (nu, lam)|` over the variables not held at a bound
    (Nocedal and Wright 2006, eq. 18.21; `nu >= 0` by clipping), replace a zero
    first-order value. Returns `(lam, nu)`.
    """
    free = ~((z <= z_lo) | (z >= z_hi))
    rows, kinds = [], []
    row = 1
    if g is not None:
        for i in range(g.size):
            if g[i] <= eta:
                rows.append(row + i)
                kinds.append(("g", i))
        row += g.size
    if c is not None:
        for i in range(c.size):
            rows.append(row + i)
            kinds.append(("c", i))
    if not rows or not free.any():
        return lam, nu
    jac = np.asarray(jac)
    a = jac[rows][:, free].T
    b = jac[0][free]
    est, *_ = np.linalg.lstsq(a, b, rcond=None)
    lam, nu = np.array(lam, float), np.array(nu, float)
    for (kind, i), value in zip(kinds, est):
        if kind == "g" and nu[i] == 0.0:
            nu[i] = max(0.0, value)
        elif kind == "c" and lam[i] == 0.0:
            lam[i] = value
    return lam, nu


class LostCandidate(RuntimeError):
    """Raised by a study's objective when Newton lost a critical point that matters
    (the critical candidate, or one close enough to it to weigh in the KS
    aggregate). The quasi-Newton line search of `optimize` catches it at a trial
    point and shortens the step; at an accepted iterate it stops the study."""


def _constraints(ev):
    g = None if ev.inequality is None else np.atleast_1d(np.asarray(ev.inequality, float))
    c = None if ev.equality is None else np.atleast_1d(np.asarray(ev.equality, float))
    return g, c


def _penalty_rows(jac, g, c, nu, mu):
    """The rows of the constraint Jacobian whose squares the augmented Lagrangian
    holds (`mu / 2 c^2`, and `mu / 2 g^2` where `g <= nu / mu`)."""
    rows = []
    row = 1
    if g is not None:
        rows += [row + i for i in range(g.size) if g[i] <= nu[i] / mu]
        row += g.size
    if c is not None:
        rows += [row + i for i in range(c.size)]
    jac = np.asarray(jac, float)
    return jac[rows] if rows else np.zeros((0, jac.shape[1]))


class _Recorder:
    """The per-iterate history, mode switches and events of `optimize`."""

    def __init__(self):
        self.history = {k: [] for k in ("step", "objective", "lagrangian", "inequality",
                                        "equality", "violation", "gradient_norm", "penalty",
                                        "params")}
        self.switches, self.events = [], []
        self.last_index = None

    def __call__(self, ev, value, pg, violation, mu, params, g, c):
        h = self.history
        step = len(h["step"])
        h["step"].append(step)
        h["objective"].append(float(ev.objective))
        h["lagrangian"].append(value)
        h["inequality"].append(None if g is None else g.tolist())
        h["equality"].append(None if c is None else c.tolist())
        h["violation"].append(violation)
        h["gradient_norm"].append(pg)
        h["penalty"].append(mu)
        h["params"].append(_named(params))
        for k, v in ev.info.items():
            h.setdefault(k, []).append(np.asarray(v).tolist())
        for e in ev.events:
            self.events.append({"step": step, **e})
        if "index" in ev.info:
            index = int(ev.info["index"])
            if self.last_index is not None and index != self.last_index:
                self.switches.append({"step": step, "from": self.last_index, "to": index})
            self.last_index = index


def _measures(z, kkt, project, g, c, nu):
    """Projected-gradient norm, largest violation, complementarity."""
    pg = float(np.max(np.abs(z - np.asarray(project(z - kkt))))) if z.size else 0.0
    violation = max([0.0] + ([float(np.max(-g))] if g is not None and g.size else [])
                    + ([float(np.max(np.abs(c)))] if c is not None and c.size else []))
    slack = float(np.max(np.abs(nu * g))) if g is not None and g.size else 0.0
    return pg, violation, slack


def _quasi_newton(jacobian, lagrangian, project, to_params, z0, z_lo, z_hi, state, params0,
                  design_fn, *, max_steps, inner_steps, gtol, ctol, penalty, penalty_growth,
                  max_step, progress, description):
    """The default inner solver of `optimize`: projected quasi-Newton with an Armijo
    backtracking search along the projection arc (Bertsekas 1982), on the
    augmented Lagrangian. Its Hessian model is `B + mu J^T J`: the exact curvature
    of the penalty terms (`J` the Jacobian of the constraints the penalty holds)
    and a damped-BFGS estimate `B` of the Lagrangian's (Nocedal and Wright 2006,
    procedure 18.2), updated from the gradient change less the penalty part, and
    kept from one subproblem to the next. Variables at a bound whose gradient
    points out of the box (within `eps = min(0.01, |z - P(z - grad)|)`) go onto
    that bound; the step on the others is the model's minimiser; the step is
    capped at `max_step` in the infinity norm of the scaled variables."""
    z = np.asarray(z0, float)
    n = z.size
    rec = _Recorder()
    evaluations = 0

    def evaluate(z, st):
        nonlocal evaluations
        evaluations += 1
        jac, ev = jacobian(jnp.asarray(z), st)
        return np.asarray(jac, float), ev

    jac, ev = evaluate(z, state)
    state = ev.state
    g, c = _constraints(ev)
    lam = np.zeros(0 if c is None else c.size)
    nu = np.zeros(0 if g is None else g.size)
    mu = penalty
    eta, omega = mu**-0.1, max(gtol, 1.0 / mu)
    B = None
    inner, stalls, fresh = 0, 0, True
    result = RESULTS.max_steps_reached
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=max_steps, desc=description, unit="eval", file=sys.stderr,
                   leave=False)
    try:
        while True:
            value, grad, kkt = (np.asarray(a) if i else a
                                for i, a in enumerate(lagrangian(ev, jac, lam, nu, mu)))
            pg_a = float(np.max(np.abs(z - np.asarray(project(z - grad))))) if n else 0.0
            violation = _measures(z, kkt, project, g, c, nu)[1]
            if (g is not None or c is not None) and (pg_a <= omega or inner >= inner_steps):
                # End of a subproblem (Conn, Gould and Toint 1991, the LANCELOT rule).
                if violation <= eta:
                    if c is not None:
                        lam = lam - mu * c
                    if g is not None:
                        nu = np.maximum(0.0, nu - mu * g)
                    lam, nu = _least_squares_multipliers(jac, g, c, lam, nu, eta, z, z_lo, z_hi)
                    eta, omega = max(eta / mu**0.9, 0.1 * ctol), max(omega / mu, 0.1 * gtol)
                else:
                    mu *= penalty_growth
                    eta, omega = mu**-0.1, max(1.0 / mu, 0.1 * gtol)
                inner = 0
                value, grad, kkt = (np.asarray(a) if i else a
                                    for i, a in enumerate(lagrangian(ev, jac, lam, nu, mu)))
                pg_a = float(np.max(np.abs(z - np.asarray(project(z - grad))))) if n else 0.0
            pg, violation, slack = _measures(z, kkt, project, g, c, nu)
            if fresh:
                rec(ev, value, pg, violation, mu, to_params(jnp.asarray(z)), g, c)
                fresh = False
            if bar is not None:
                bar.n = evaluations
                bar.set_postfix(f=f"{float(ev.objective):.6g}", pg=f"{pg:.1e}",
                                viol=f"{violation:.1e}")
                bar.refresh()
            if pg <= gtol and violation <= ctol and slack <= ctol:
                result = RESULTS.successful
                break
            if evaluations >= max_steps:
                break
            lost = None
            for attempt in range(2 if B is not None else 1):
                # The model's step on the free variables.
                eps = min(0.01, pg_a)
                held = ((z <= z_lo + eps) & (grad > 0)) | ((z >= z_hi - eps) & (grad < 0))
                free = ~held
                jp_ = _penalty_rows(jac, g, c, nu, mu)
                base = B if B is not None and attempt == 0 else (
                    max(float(np.max(np.abs(grad))), 1e-12) / max_step * np.eye(n))
                hess = base + mu * jp_.T @ jp_
                # the eps-active variables go onto their bounds (Bertsekas 1982)
                d = np.where(held, np.where(grad > 0, z_lo, z_hi) - z, 0.0)
                if free.any():
                    d[free] = -np.linalg.solve(hess[np.ix_(free, free)], grad[free])
                if not float(grad @ d) < 0:
                    d = -grad * max_step / max(float(np.max(np.abs(grad))), 1e-300)
                size = float(np.max(np.abs(d))) if n else 0.0
                if size > max_step:
                    d *= max_step / size
                t, accepted = 1.0, False
                for _ in range(12 * (n > 0)):
                    if evaluations >= max_steps:
                        break
                    zt = np.asarray(project(z + t * d))
                    if not np.any(zt != z):
                        break
                    try:
                        jac_t, ev_t = evaluate(zt, state)
                    except LostCandidate as err:
                        lost = (float(np.max(np.abs(zt - z))), str(err))
                        if lost[0] <= 1e-6:
                            break
                        t *= 0.25
                        continue
                    value_t = lagrangian(ev_t, jac_t, lam, nu, mu)[0]
                    slope = float(grad @ (zt - z))
                    if value_t <= value + 1e-4 * slope:
                        accepted = True
                        break
                    # the minimiser of the quadratic through value, slope and value_t
                    denom = 2.0 * (value_t - value - slope)
                    t *= min(0.5, max(0.1, -slope / denom if denom > 0 else 0.5))
                if accepted or evaluations >= max_steps or (lost and lost[0] <= 1e-6):
                    break
            if lost and lost[0] <= 1e-6 and not accepted:
                # The objective ends within 1e-6 (scaled) of the iterate: its critical
                # point disappears there (a flutter interval closes).
                rec.events.append({"step": len(rec.history["step"]) - 1,
                                   "event": "critical_lost",
                                   "message": f"{lost[1]} (within {lost[0]:.1e} of this "
                                              "iterate, scaled variables)"})
                result = RESULTS.step_size_too_small
                break
            if not accepted:
                if evaluations >= max_steps:
                    break
                B = None
                fresh = False
                stalls += 1
                if stalls >= 2 or (g is None and c is None):
                    # no decrease even along the gradient: the values are at their
                    # rounding level
                    result = RESULTS.step_size_too_small
                    break
                inner = inner_steps  # end the subproblem
                continue
            stalls = 0
            grad_t = np.asarray(lagrangian(ev_t, jac_t, lam, nu, mu)[1])
            s = zt - z
            jt = _penalty_rows(jac_t, *_constraints(ev_t), nu, mu)
            y = grad_t - grad - mu * (jt.T @ (jt @ s) if jt.size else 0.0)
            if B is None:
                sy, yy = float(s @ y), float(y @ y)
                B = (yy / sy if sy > 0 else max(float(np.max(np.abs(grad))), 1e-12)
                     / max_step) * np.eye(n)
            bs = B @ s
            sbs = float(s @ bs)
            if sbs > 0:
                sy = float(s @ y)
                theta = 1.0 if sy >= 0.2 * sbs else 0.8 * sbs / (sbs - sy)
                r = theta * y + (1 - theta) * bs
                B = B - np.outer(bs, bs) / sbs + np.outer(r, r) / float(s @ r)
            z, jac, ev = zt, jac_t, ev_t
            state = ev.state
            g, c = _constraints(ev)
            inner += 1
            fresh = True
    finally:
        if bar is not None:
            bar.close()
    return _result(to_params(jnp.asarray(z)), params0, design_fn, ev, nu, lam,
                   rec.history, rec.switches, evaluations, result, state, rec.events)


def optimize(
    fn: Callable,
    params0,
    *,
    bounds: dict | None = None,
    state=None,
    design_fn: Callable | None = None,
    optimizer: optax.GradientTransformation | None = None,
    max_steps: int = 200,
    inner_steps: int = 20,
    gtol: float = 1e-4,
    ctol: float = 1e-6,
    penalty: float = 10.0,
    penalty_growth: float = 2.0,
    decay: float = 0.5,
    max_step: float = 0.2,
    progress: bool = True,
    description: str = "optimize",
) -> OptimizationResult:
    """Minimise `fn(params, state).objective` subject to its constraints.

    Bounds by projection on scaled variables, constraints by an augmented
    Lagrangian (module docstring) whose inner minimisations are, by default,
    projected quasi-Newton steps with a backtracking line search, or optax
    updates (`optimizer`; its state re-initialised at each subproblem).
    `jax.jacrev` differentiates `fn` eagerly (not jitted), so `fn` may call
    host-side solvers such as `critical_speeds`.

    **Arguments:**

    - `fn`: `fn(params, state) -> Evaluation`; `state` is what the previous call
      returned in `Evaluation.state` (the first call gets `state`).
    - `params0`: the starting parameters, a pytree of arrays (a dict
      `{name: value}` for `bounds` and the history's names).
    - `bounds`: `{name: (lo, hi)}` over the keys of a dict `params0`; missing
      names are unbounded.
    - `state`: the first state passed to `fn`.
    - `design_fn`: `params -> Design`, to report the designs (optional).
    - `optimizer`: None (default) for the projected quasi-Newton method (module
      docstring), or an optax `GradientTransformation` on the scaled variables
      (e.g. `optax.adam(0.02)`: a bounded variable spans `[0, 1]`).
    - `max_steps`: the most evaluations of `fn` with its Jacobian.
    - `inner_steps`: the most steps per augmented-Lagrangian subproblem (the
      quasi-Newton one ends sooner when the projected gradient of `L_A` is below
      a tolerance that tightens as the penalty grows, LANCELOT's `omega`; the
      optax one when it is below `gtol`).
    - `gtol`, `ctol`: tolerances of the stopping rule: the infinity norm of the
      projected gradient, in scaled variables, of the Lagrangian
      `f - nu . g - lam . c` at the current multipliers (`<= gtol`), the largest
      constraint violation and the complementarity `max |nu_i g_i|` in the units
      of the constraints (`<= ctol`).
    - `penalty`, `penalty_growth`: the starting penalty `mu` and its growth factor.
    - `decay`: the optax updates are annealed within each subproblem (a cosine
      from 1 to 0 over `inner_steps`) and scaled by a factor that is multiplied
      by `decay` (default 0.5; 1 for never) after a subproblem that oscillated
      (net displacement under half its path length): so that a constant-step
      optimizer such as adam settles to the tolerances instead of oscillating at
      the size of its step, without limiting how far a steady descent travels.
      Optax only.
    - `max_step`: the quasi-Newton step's largest size, infinity norm in scaled
      variables (default 0.2; the studies default to 0.05, a twentieth of a
      bounded variable's range, which keeps their warm-started Newton solves on
      their branches).
    - `progress`: a tqdm bar on stderr (default True).
    - `description`: the bar's label.

    **Returns:** an `OptimizationResult`.

    **Raises:** `ValueError` for bad bounds, a start outside them, non-positive
    settings, or an `fn` that does not return an `Evaluation`.
    """
    for name, value in (("max_steps", max_steps), ("inner_steps", inner_steps)):
        if not (isinstance(value, int) and value >= 1):
            raise ValueError(f"`{name}` must be a positive integer, got {value!r}.")
    for name, value in (("gtol", gtol), ("ctol", ctol), ("penalty", penalty),
                        ("max_step", max_step)):
        if not (isinstance(value, int | float) and value > 0):
            raise ValueError(f"`{name}` must be a positive number, got {value!r}.")
    if not (isinstance(decay, int | float) and 0 < decay <= 1):
        raise ValueError(f"`decay` must be a number in (0, 1], got {decay!r}.")
    if not (isinstance(penalty_growth, int | float) and penalty_growth >= 1):
        raise ValueError(f"`penalty_growth` must be a number >= 1, got {penalty_growth!r}.")
    x0, unravel, lo, hi = _flat_bounds(params0, bounds)
    bounded = np.isfinite(lo) & np.isfinite(hi)
    if np.any(np.isfinite(lo) != np.isfinite(hi)):
        raise ValueError("`bounds` must give both lo and hi (finite) for a bounded parameter.")
    offset = np.where(bounded, lo, 0.0)
    scale = np.where(bounded, hi - lo, np.maximum(np.abs(x0), 1.0))
    z_lo = np.where(bounded, 0.0, -np.inf)
    z_hi = np.where(bounded, 1.0, np.inf)
    offset_j, scale_j = jnp.asarray(offset), jnp.asarray(scale)

    def to_params(z):
        return unravel(offset_j + scale_j * z)

    def project(z):
        return jnp.clip(z, z_lo, z_hi)

    opt = optimizer
    if opt is not None and not isinstance(opt, optax.GradientTransformation):
        raise ValueError(
            f"`optimizer` must be an optax GradientTransformation (e.g. optax.adam(0.02)), "
            f"got {type(opt).__name__}."
        )

    def parts(z, st):
        ev = fn(to_params(z), st)
        if not isinstance(ev, Evaluation):
            raise ValueError(
                "`fn` must return a jaxplate Evaluation(objective, inequality, equality, "
                f"state, info), got {type(ev).__name__}."
            )
        pieces = [jnp.reshape(jnp.asarray(ev.objective), (1,))]
        for c in (ev.inequality, ev.equality):
            if c is not None:
                pieces.append(jnp.atleast_1d(jnp.asarray(c)))
        return jnp.concatenate(pieces), ev

    # One evaluation per step: the Jacobian of (f, g, c) in z (a reverse pass per
    # row), so that a multiplier update needs no new evaluation.
    jacobian = jax.jacrev(parts, has_aux=True)

    def lagrangian(ev, jac, lam, nu, mu):
        """`L_A` and its gradient, and the gradient of the ordinary Lagrangian
        `f - nu g - lam c` with the current multipliers (the stationarity test)."""
        f = float(ev.objective)
        grad = np.array(jac[0])
        kkt = np.array(jac[0])
        row = 1
        if ev.inequality is not None:
            g = np.atleast_1d(np.asarray(ev.inequality, float))
            dg = np.asarray(jac[row:row + g.size])
            row += g.size
            active = g <= nu / mu
            f += float(np.sum(np.where(active, -nu * g + 0.5 * mu * g**2, -0.5 * nu**2 / mu)))
            grad += np.where(active, -nu + mu * g, 0.0) @ dg
            kkt -= nu @ dg
        if ev.equality is not None:
            c = np.atleast_1d(np.asarray(ev.equality, float))
            dc = np.asarray(jac[row:row + c.size])
            f += float(-np.sum(lam * c) + 0.5 * mu * np.sum(c**2))
            grad += (-lam + mu * c) @ dc
            kkt -= lam @ dc
        return f, jnp.asarray(grad), jnp.asarray(kkt)

    if opt is None:
        return _quasi_newton(
            jacobian, lagrangian, project, to_params, jnp.asarray((x0 - offset) / scale),
            z_lo, z_hi, state, params0, design_fn, max_steps=max_steps,
            inner_steps=inner_steps, gtol=gtol, ctol=ctol, penalty=float(penalty),
            penalty_growth=float(penalty_growth), max_step=float(max_step),
            progress=progress, description=description,
        )

    z = jnp.asarray((x0 - offset) / scale)
    lam = nu = None
    mu = float(penalty)
    history = {k: [] for k in ("step", "objective", "lagrangian", "inequality", "equality",
                               "violation", "gradient_norm", "penalty", "params")}
    switches, events = [], []
    opt_state = opt.init(z)
    inner = 0
    factor = 1.0  # step scale, decayed when a subproblem oscillates
    z_start, path = z, 0.0
    eta = mu**-0.1
    last_index = None
    result = RESULTS.max_steps_reached
    ev = None
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=max_steps, desc=description, unit="step", file=sys.stderr,
                   leave=False)
    try:
        for step in range(max_steps):
            z_eval = z
            jac, ev = jacobian(z, state)
            state = ev.state
            g = None if ev.inequality is None else np.atleast_1d(np.asarray(ev.inequality, float))
            c = None if ev.equality is None else np.atleast_1d(np.asarray(ev.equality, float))
            if lam is None:  # multipliers sized by the first evaluation
                lam = np.zeros(0 if c is None else c.size)
                nu = np.zeros(0 if g is None else g.size)
            value, grad, kkt = lagrangian(ev, jac, lam, nu, mu)
            pg = float(jnp.max(jnp.abs(z - project(z - kkt)))) if z.size else 0.0
            violation = max([0.0] + ([float(np.max(-g))] if g is not None and g.size else [])
                            + ([float(np.max(np.abs(c)))] if c is not None and c.size else []))
            # complementarity of the inequality multipliers: nu_i g_i = 0 at a KKT point
            slack = float(np.max(np.abs(nu * g))) if g is not None and g.size else 0.0
            history["step"].append(step)
            history["objective"].append(float(ev.objective))
            history["lagrangian"].append(value)
            history["inequality"].append(None if g is None else g.tolist())
            history["equality"].append(None if c is None else c.tolist())
            history["violation"].append(violation)
            history["gradient_norm"].append(pg)
            history["penalty"].append(mu)
            history["params"].append(_named(to_params(z)))
            for k, v in ev.info.items():
                history.setdefault(k, []).append(np.asarray(v).tolist())
            events += [{"step": step, **e} for e in ev.events]
            if "index" in ev.info:
                index = int(ev.info["index"])
                if last_index is not None and index != last_index:
                    switches.append({"step": step, "from": last_index, "to": index})
                last_index = index
            if bar is not None:
                bar.update(1)
                bar.set_postfix(f=f"{float(ev.objective):.6g}", pg=f"{pg:.1e}",
                                viol=f"{violation:.1e}")
            if pg <= gtol and violation <= ctol and slack <= ctol:
                result = RESULTS.successful
                break
            inner += 1
            if float(jnp.max(jnp.abs(z - project(z - grad)))) <= gtol or inner >= inner_steps:
                # End of a subproblem (Conn, Gould and Toint 1991, the LANCELOT rule):
                # first-order multiplier updates when the violation is below eta, which
                # is then tightened; otherwise a larger penalty and a looser eta.
                if violation <= eta:
                    if c is not None:
                        lam = lam - mu * c
                    if g is not None:
                        nu = np.maximum(0.0, nu - mu * g)
                    lam, nu = _least_squares_multipliers(jac, g, c, lam, nu, eta,
                                                         np.asarray(z), z_lo, z_hi)
                    eta = max(eta / mu**0.9, 0.1 * ctol)
                else:
                    mu *= penalty_growth
                    eta = mu**-0.1
                net = float(jnp.max(jnp.abs(z - z_start))) if z.size else 0.0
                if net < 0.5 * path:
                    factor *= decay
                z_start, path = z, 0.0
                inner = 0
                opt_state = opt.init(z)
                value, grad, _ = lagrangian(ev, jac, lam, nu, mu)
            updates, opt_state = opt.update(grad, opt_state, z)
            # Annealed within a subproblem (cosine, so that it ends near its minimiser)
            # and decayed from one to the next.
            anneal = factor * 0.5 * (1.0 + math.cos(math.pi * inner / inner_steps))
            updates = jax.tree.map(lambda u: u * anneal, updates)
            z_new = project(optax.apply_updates(z, updates))
            path += float(jnp.max(jnp.abs(z_new - z))) if z.size else 0.0
            z = z_new
    finally:
        if bar is not None:
            bar.close()
    return _result(to_params(z_eval), params0, design_fn, ev, nu, lam, history, switches,
                   len(history["step"]), result, state, events)


def _result(params, params0, design_fn, ev, nu, lam, history, switches, evaluations,
            result, state, events) -> OptimizationResult:
    """The `OptimizationResult` of either inner solver's run."""
    return OptimizationResult(
        params=params,
        initial_params=params0,
        design=None if design_fn is None else design_fn(params),
        initial_design=None if design_fn is None else design_fn(params0),
        objective=jnp.asarray(ev.objective),
        inequality=ev.inequality,
        equality=ev.equality,
        multipliers={"inequality": np.asarray(nu).tolist(),
                     "equality": np.asarray(lam).tolist()},
        history=history,
        mode_switches=switches,
        num_steps=len(history["step"]),
        num_evaluations=evaluations,
        result=result,
        state=state,
        events=events,
    )


# ---------------------------------------------------------------------------
# The three studies


_AGGREGATES = ("ks", "min")


def _check_study(design_fn, params0, aggregate):
    if not callable(design_fn):
        raise ValueError(
            "`design_fn` must be a function params -> jaxplate.Design, got "
            f"{type(design_fn).__name__}."
        )
    design0 = design_fn(params0)
    if not isinstance(design0, Design):
        raise ValueError(
            f"`design_fn(params0)` must return a jaxplate.Design, got {type(design0).__name__}."
        )
    if aggregate not in _AGGREGATES:
        raise ValueError(
            f"`aggregate` must be one of {_AGGREGATES} (the smooth KS aggregate or the exact "
            f"minimum of the candidate speeds), got {aggregate!r}."
        )
    return design0


@eqx.filter_jit
def _growth_rates(system, speeds):
    """`max Re(lambda) / max |lambda|` of `system`'s spectrum at each speed."""
    lam = jax.vmap(system.eigenvalues)(speeds)
    return jnp.max(lam.real, axis=1) / jnp.max(jnp.abs(lam), axis=1)


def _screen(design, modes, v_first, num):
    """The lowest of `num` speeds on `(0, 0.999 v_first]` where the flat state of
    `design` is unstable (a growth rate above `1e-6 |lambda|_max`), or None."""
    model = build(jax.lax.stop_gradient(design), modes)
    speeds = jnp.linspace(0.0, 0.999 * v_first, num + 1)[1:]
    rates = np.asarray(_growth_rates(model.system(), speeds))
    bad = np.flatnonzero(rates > 1e-6)
    return float(speeds[bad[0]]) if bad.size else None


def _speed_study(design_fn, params0, modes, candidates, v_max, kinds, rho, aggregate,
                 screen=201):
    """The starting design, the study's first state (`{"ids", "candidates"}`, the ids
    the candidates' indices among the starting ones), `V_ref`, and
    `speeds(params, state) -> (V, state, info, events)`.

    A candidate that cannot be followed to the new design (`_follow`: no critical
    point on its branch; its flutter interval closed) is dropped, with an event,
    unless it was the critical one at the previous iterate: then `LostCandidate`
    (the quasi-Newton line search shortens its step; otherwise the study stops)."""
    design0 = _check_study(design_fn, params0, aggregate)
    if candidates is None:
        candidates = critical_candidates(design0, modes, v_max, kinds=kinds)
    first = critical_speeds(design0, modes, candidates, rho=rho)
    v_ref = float(first.minimum)
    count = len(first.candidates)

    def speeds(params, state):
        ids, cands = state["ids"], state["candidates"]
        cs = critical_speeds(design_fn(params), modes, cands, rho=rho, v_ref=v_ref)
        ok = np.asarray(cs.converged)
        events = []
        keep = list(range(len(cands)))
        if not ok.all():
            previous = [float(p.speed) for p in cands]
            critical = int(np.argmin(previous))
            if not ok[critical]:
                raise LostCandidate(
                    f"the critical candidate {ids[critical]} ({cands[critical].kind}, last "
                    f"at {previous[critical]:.6g} m/s) has no critical point on its branch at "
                    f"params {_named(params)}: it disappeared there (its flutter interval "
                    "closed) or Newton could not follow it; take smaller steps (`max_step`, "
                    "or a smaller learning rate) or tighter bounds."
                )
            keep = [i for i in keep if ok[i]]
            for i in np.flatnonzero(~ok):
                events.append({
                    "event": "dropped", "candidate": ids[i], "kind": cands[i].kind,
                    "speed": previous[i],
                    "message": f"candidate {ids[i]} ({cands[i].kind}, last at "
                               f"{previous[i]:.6g} m/s) has no critical point on its branch "
                               "(disappeared): dropped",
                })
        v_all = cs.speeds[jnp.asarray(keep)]
        if screen:
            v_first = float(jnp.min(jax.lax.stop_gradient(v_all)))
            unstable = _screen(design_fn(params), modes, v_first, screen)
            if unstable is not None:
                raise LostCandidate(
                    f"the flat state is unstable at {unstable:.6g} m/s, below the lowest "
                    f"followed critical speed {v_first:.6g} m/s, at params {_named(params)}: "
                    "a critical point appeared (or a candidate's Newton solve jumped to "
                    "another branch) that the candidates do not hold; take smaller steps "
                    "(`max_step`) or give more candidates."
                )
        ks = ks_aggregate(v_all, rho, v_ref)
        minimum = jnp.min(v_all)
        local = int(np.argmin(np.asarray(jax.lax.stop_gradient(v_all))))
        kept_ids = tuple(ids[i] for i in keep)
        full = [None] * count
        for i, v in zip(kept_ids, np.asarray(jax.lax.stop_gradient(v_all))):
            full[i] = float(v)
        v = ks if aggregate == "ks" else minimum
        info = {"index": kept_ids[local], "v_ks": ks, "v_min": minimum, "speeds": full,
                "followed": len(keep)}
        new = {"ids": kept_ids, "candidates": tuple(cs.candidates[i] for i in keep)}
        return v, new, info, tuple(events)

    state0 = {"ids": tuple(range(count)), "candidates": tuple(first.candidates)}
    return design0, state0, v_ref, speeds


def maximize_critical_speed(
    design_fn: Callable,
    params0: dict,
    modes,
    *,
    bounds: dict | None = None,
    fixed_mass: bool = True,
    candidates=None,
    v_max: float | None = None,
    kinds: tuple[str, ...] | None = None,
    rho: float = 50.0,
    aggregate: str = "ks",
    screen: int = 201,
    **options,
) -> OptimizationResult:
    """Maximise the first critical speed of `design_fn(params)`, at fixed mass.

    The objective is `-V / V_0` (`V` the KS aggregate or the exact minimum of the
    candidates' speeds, `V_0` the starting minimum); with `fixed_mass` the
    equality `m(params) / m_0 - 1 = 0` (`plate_mass`) enters the augmented
    Lagrangian (a parametrisation that keeps the mass itself, such as ply angles,
    needs none).

    **Arguments:**

    - `design_fn`: `params -> Design`; `params0`: the start, a dict of arrays.
    - `modes`: as `build`.
    - `bounds`, `**options`: as `optimize` (`max_step` defaults to 0.05 here).
    - `fixed_mass`: hold the plate's mass at its starting value (default True).
    - `candidates`: the critical points to follow (default
      `critical_candidates(design_fn(params0), modes, v_max, kinds=kinds)`).
    - `rho`: of the KS aggregate; `aggregate`: `"ks"` (default) or `"min"`.
    - `screen`: the number of speeds on `(0, 0.999 V_min]` at which each
      evaluation checks that the flat state is stable (default 201; 0 for none):
      an instability there means a critical point the candidates do not hold (a
      new flutter interval, or a Newton solve that jumped branches with a matching
      mode shape), and raises `LostCandidate` (the line search steps back).

    **Returns:** an `OptimizationResult`; its history adds `index` (the critical
    candidate, by its index among the starting candidates), `v_ks`, `v_min`,
    `speeds` (one per starting candidate, None once dropped) and `followed` (how
    many are still followed) per step; `state` is `{"ids", "candidates"}`, the
    candidates still followed (re-solved at the last iterate) and their indices.
    A candidate whose critical point disappears (its flutter interval closes) is
    dropped with an event in `events`; if it was the critical one, the
    quasi-Newton line search steps back, and a study whose accepted iterate loses
    it stops with `LostCandidate` (a `RuntimeError`).

    **Raises:** `ValueError` as `optimize` and `critical_candidates`, for a
    `design_fn` that does not give a `Design`, or an unknown `aggregate`.
    """
    if not (isinstance(screen, int) and screen >= 0):
        raise ValueError(f"`screen` must be an integer >= 0 (0: no check), got {screen!r}.")
    design0, cands, v_ref, speeds = _speed_study(design_fn, params0, modes, candidates,
                                                 v_max, kinds, rho, aggregate, screen)
    m0 = float(plate_mass(design0))

    def fn(params, state):
        v, new, info, events = speeds(params, state)
        equality = jnp.stack([plate_mass(design_fn(params)) / m0 - 1.0]) if fixed_mass else None
        return Evaluation(-v / v_ref, equality=equality, state=new, info=info, events=events)

    options.setdefault("description", "max critical speed")
    options.setdefault("max_step", 0.05)
    return optimize(fn, params0, bounds=bounds, state=cands, design_fn=design_fn, **options)


def minimize_mass(
    design_fn: Callable,
    params0: dict,
    modes,
    *,
    operating_speed: float,
    margin: float = 0.0,
    bounds: dict | None = None,
    candidates=None,
    v_max: float | None = None,
    kinds: tuple[str, ...] | None = None,
    rho: float = 50.0,
    aggregate: str = "ks",
    screen: int = 201,
    **options,
) -> OptimizationResult:
    """Minimise the plate's mass subject to `V_crit >= (1 + margin) V_op`.

    The objective is `m / m_0` (`plate_mass`), the inequality
    `V / ((1 + margin) V_op) - 1 >= 0` with `V` the KS aggregate (default: a lower
    bound of the first critical speed, so a conservative constraint) or the exact
    minimum of the candidates' speeds.

    **Arguments:** as `maximize_critical_speed`, and `operating_speed` (m/s, > 0),
    `margin` (>= 0, e.g. 0.15 for 15 %).

    **Returns:** an `OptimizationResult` (history as `maximize_critical_speed`).

    **Raises:** `ValueError` for a non-positive `operating_speed` or a negative
    `margin`, and as `maximize_critical_speed`.
    """
    if not (isinstance(screen, int) and screen >= 0):
        raise ValueError(f"`screen` must be an integer >= 0 (0: no check), got {screen!r}.")
    if not (isinstance(operating_speed, int | float) and operating_speed > 0):
        raise ValueError(
            f"`operating_speed` must be a positive speed in m/s, got {operating_speed!r}."
        )
    if not (isinstance(margin, int | float) and margin >= 0):
        raise ValueError(f"`margin` must be a number >= 0 (0.15 for 15 %), got {margin!r}.")
    design0, cands, _, speeds = _speed_study(design_fn, params0, modes, candidates, v_max,
                                             kinds, rho, aggregate, screen)
    m0 = float(plate_mass(design0))
    target = (1.0 + margin) * float(operating_speed)

    def fn(params, state):
        v, new, info, events = speeds(params, state)
        return Evaluation(plate_mass(design_fn(params)) / m0,
                          inequality=jnp.stack([v / target - 1.0]), state=new, info=info,
                          events=events)

    options.setdefault("description", "min mass")
    options.setdefault("max_step", 0.05)
    return optimize(fn, params0, bounds=bounds, state=cands, design_fn=design_fn, **options)


def minimize_cycle_amplitude(
    design_fn: Callable,
    params0: dict,
    modes,
    *,
    speed: float,
    bounds: dict | None = None,
    fixed_mass: bool = True,
    cycle=None,
    **options,
) -> OptimizationResult:
    """Minimise the limit-cycle amplitude of `design_fn(params)` at a flow speed.

    The objective is `A / A_0`, `A` the cycle's amplitude from
    `limit_cycle_function` (exact gradients by implicit differentiation of the
    shooting equations); every evaluation runs shooting Newton from the starting
    cycle, so the study suits moderate design changes. With `fixed_mass`, as
    `maximize_critical_speed`.

    **Arguments:** as `maximize_critical_speed` (`max_step` 0.05), and `speed` (m/s, past the Hopf
    point so that a cycle exists), `cycle` (a successful `LimitCycle` of
    `build(design_fn(params0), modes, nonlinear=True)` at `speed`; default
    `limit_cycle` of it).

    **Returns:** an `OptimizationResult`; its history adds `amplitude` (m) and
    `period` (s).

    **Raises:** `ValueError` for a non-positive `speed`, no cycle at the start, and
    as `optimize`.
    """
    from .cycle_sensitivity import limit_cycle_function
    from .periodic import limit_cycle

    if not (isinstance(speed, int | float) and speed > 0):
        raise ValueError(f"`speed` must be a positive flow speed in m/s, got {speed!r}.")
    design0 = _check_study(design_fn, params0, "ks")
    if cycle is None:
        cycle = limit_cycle(build(design0, modes, nonlinear=True), float(speed))
    if result_name(cycle.result) != "successful":
        raise ValueError(
            f"no limit cycle at `speed` = {speed} m/s for the starting design "
            f"({result_name(cycle.result)}): choose a speed past the Hopf point."
        )
    f = limit_cycle_function(cycle, design0, modes)
    a0 = abs(float(f(design0)["amplitude"]))
    m0 = float(plate_mass(design0))

    def fn(params, state):
        d = design_fn(params)
        out = f(d)
        equality = jnp.stack([plate_mass(d) / m0 - 1.0]) if fixed_mass else None
        return Evaluation(jnp.abs(out["amplitude"]) / a0, equality=equality,
                          info={"amplitude": jnp.abs(out["amplitude"]), "period": out["period"]})

    options.setdefault("description", "min cycle amplitude")
    options.setdefault("max_step", 0.05)
    return optimize(fn, params0, bounds=bounds, design_fn=design_fn, **options)


__all__ = [
    "CriticalSpeeds",
    "Evaluation",
    "LostCandidate",
    "OptimizationResult",
    "critical_candidates",
    "critical_speeds",
    "ks_aggregate",
    "maximize_critical_speed",
    "minimize_cycle_amplitude",
    "minimize_mass",
    "optimize",
    "parametrize",
    "plate_mass",
]
