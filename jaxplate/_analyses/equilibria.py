"""Static equilibria (buckled states) of the reduced model, by arclength continuation.

At a divergence speed `V_d` the flat state loses stability. With `x` the divergence mode
and `theta = s x`, projecting `Kh(V) q + Nh(q) = 0` on `x` gives the normal form

    x.Kh(V).x + x.Q(x) s + x.C(x) s^2 = 0       (s != 0),

`Q` the quadratic (shell) and `C` the cubic von Karman force. For a flat plate
`Q = 0` (`R(-theta) = -R(theta)`): a pitchfork, buckled states in pairs `+-theta`
with `s^2 = -x.K(V).x / x.C(x) ~ (V - V_d)`, amplitude growing like
`sqrt(V - V_d)`. For a shallow shell `Q != 0`: a transcritical bifurcation, whose
branches may fold back (snap-through).

The branch of `F(q, V) = Kh(V) q + Nh(q) = 0` is followed by `continuation` from the
normal form's root of the requested sign; stability comes from one eigenvalue sweep
about `z = (q, 0)`, counted as in `stability_map`.
"""

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .. import _program_store
from .._models.system import AbstractSystem
from .._physics.basis import max_deflection
from .._solution import RESULTS, result_message, result_name, with_throw
from .._validation import check_count, check_nonnegative
from .continuation import (
    AbstractContinuationProblem,
    Branch,
    PseudoArclength,
    branch_tangent,
    continuation,
    correct_on_hyperplane,
)
from .eigencounts import onset_kind, unstable_counts
from .stability import eigenvalue_sweep


class EquilibriumProblem(AbstractContinuationProblem):
    """Static equilibria `Kh(V) q + Nh(q) = 0` of a system, continued in `V` (m/s).

    `u = q` is the nondimensional modal state (`theta / h` for a `ReducedModel`);
    stability is that of the linearisation about `z = (q, 0)`, from
    `eigenvalue_sweep` and `unstable_counts`.

    **Fields:** `system`, an `AbstractSystem` (e.g. a `ReducedModel`).
    """

    system: AbstractSystem

    def residual(self, u, p, args):
        del args
        return self.system.static_residual(u, p)

    def stability(self, u, p) -> tuple[int, int]:
        return _counts(self.system, np.array([float(p)]), np.asarray(u)[None, :])[0]

    def stability_batch(self, us, ps) -> list[tuple[int, int]]:
        us, ps = np.asarray(us), np.asarray(ps, dtype=float)
        return _counts(self.system, ps, us) if ps.size else []


def _counts(system: AbstractSystem, speeds, q) -> list[tuple[int, int]]:
    """Unstable counts about the static states `q` `(S, n)` at `speeds` `(S,)`."""
    z = np.concatenate([q, np.zeros_like(q)], axis=1)
    eigs = eigenvalue_sweep(system, speeds, states=z)
    omega = float(system.time_scale)
    return [unstable_counts(e, omega) for e in eigs]


# Largest |q| (in thicknesses) below which a state is the flat one.
_TRIVIAL = 1e-9


def divergence_modes(model) -> tuple[np.ndarray, np.ndarray]:
    """Divergence speeds (m/s, ascending; `inf` where none) and mode shapes of a
    conservative `ReducedModel` (`LinearModel.divergence_modes`)."""
    speeds, shapes = model.linear.divergence_modes()
    return np.asarray(speeds), np.asarray(shapes)


class EquilibriumBranch(eqx.Module):
    """A branch of static states against speed (SI units).

    The arrays are samples of the continued branch at every crossing of each
    requested speed, in arclength order (once per state inside a fold's range), or
    the continuation points when no speeds were requested. A speed not reached, or
    whose Newton solve failed, has `converged = False`, NaN `theta` and
    `max_deflection`, and counts `-1`.

    **Fields:**

    - `speeds` (m/s), `theta` (m, `(S, N)`), `max_deflection` (m, the largest `|w|`
      on a 41 x 41 grid of the plate);
    - `real_unstable`, `complex_unstable` (counts of the linearisation, as in
      `stability_map`), `stable`;
    - `newton_steps`, `converged` (bool per sample);
    - `divergence_speed` (m/s, where the branch is born), `sign` (+1 or -1, which
      root of the normal form);
    - `branch`: the underlying `Branch` (nondimensional `q = theta / h`) with its
      `events` (folds, branch points, stability changes);
    - `result`: `spurious_root` when a sample fell onto the flat state (those have
      `converged = False`), else the continuation's (`left_parameter_range` when it
      covered the range).
    """

    speeds: np.ndarray
    theta: np.ndarray
    max_deflection: np.ndarray
    real_unstable: np.ndarray
    complex_unstable: np.ndarray
    stable: np.ndarray
    newton_steps: np.ndarray
    converged: np.ndarray
    divergence_speed: float
    branch: Branch
    result: RESULTS
    length: float
    modes: int | tuple[int, int] = eqx.field(static=True)
    sign: int = eqx.field(static=True)

    @property
    def folds(self) -> tuple:
        """The fold events of the branch (`BranchEvent`s, nondimensional state)."""
        return self.branch.events_named("fold")

    def path(self) -> dict:
        """The continuation points themselves in SI units: `speeds`, `theta`,
        `max_deflection`, `stable` (arclength order; folds included)."""
        theta = self.branch.states * self.length
        return {
            "speeds": self.branch.parameter, "theta": theta,
            "max_deflection": max_deflection(theta, self.modes), "stable": self.branch.stable,
        }

    def event_list(self) -> list[dict]:
        """The branch's events in SI units (speed, state, largest deflection)."""
        out = []
        for e in self.branch.events:
            theta = np.asarray(e.state) * self.length
            out.append({
                "kind": e.name, "speed": float(e.parameter),
                "max_deflection": float(max_deflection(theta, self.modes)), "theta": theta.tolist(),
            })
        return out

    def to_dict(self) -> dict:
        path = self.path()
        samples = ("speeds", "max_deflection", "stable", "real_unstable", "complex_unstable",
                   "newton_steps", "converged", "theta")
        return {
            "result": result_name(self.result),
            "message": result_message(self.result),
            "divergence_speed": self.divergence_speed,
            "sign": self.sign,
            **{k: getattr(self, k).tolist() for k in samples},
            "events": self.event_list(),
            "path": {**{k: path[k].tolist() for k in ("speeds", "max_deflection", "stable")},
                     "num_rejected": int(self.branch.num_rejected)},
        }


def mirrored_branch(model, branch: EquilibriumBranch) -> EquilibriumBranch:
    """The other member of a flat plate's symmetric pair: `branch` with every state
    `theta -> -theta` and its `sign` flipped, without a second continuation.

    A flat plate's von Karman force is odd and its linearisation even, so `-theta` is
    a state wherever `theta` is, equally stable; `equilibrium_branch(sign=-sign)`
    gives the same numbers (IEEE arithmetic rounds symmetrically).

    **Arguments:** `model`, the `ReducedModel` the branch was computed with (its
    von Karman terms say whether the symmetry holds); `branch`, an
    `EquilibriumBranch` of it.

    **Raises:** `ValueError` for a model without von Karman terms or a shell (its
    quadratic terms break the symmetry: compute the other branch with
    `equilibrium_branch(model, ..., sign=-branch.sign)`).
    """
    nl = getattr(model, "nonlinear", None)
    if nl is None:
        raise ValueError("`model` has no von Karman terms: pass the ReducedModel the "
                         "branch was computed with.")
    if nl.shell:
        raise ValueError(
            "`model` is a shell (nonzero curvature): its quadratic terms break the "
            "w -> -w symmetry, so the other branch is not the mirror image; compute it "
            f"with equilibrium_branch(model, ..., sign={-branch.sign}).")
    c = branch.branch
    n = c.states.shape[1]
    tangents = np.array(c.tangents, dtype=float, copy=True)
    tangents[:, :n] *= -1.0  # the speed's component stays
    mirrored = dataclasses.replace(
        c, states=-np.asarray(c.states), tangents=tangents,
        events=tuple(dataclasses.replace(e, state=-np.asarray(e.state)) for e in c.events))
    return dataclasses.replace(branch, theta=-np.asarray(branch.theta), branch=mirrored,
                               sign=-branch.sign)


@_program_store.stored
def _normal_form_terms(model, x, speed):
    """`(x.Kh(V).x, x.Nh(x), x.Nh(-x))`: one program."""
    return (x @ (model.stiffness(speed) @ x), x @ model.nonlinear_force(x),
            x @ model.nonlinear_force(-x))


def _normal_form_start(model, x, speed, sign):
    """The root `s` of the requested sign of `a + b s + c s^2 = 0` (module docstring)."""
    a, plus, minus = (float(t) for t in
                      _normal_form_terms(model, np.asarray(x), np.asarray(speed, float)))
    b, c = 0.5 * (plus + minus), 0.5 * (plus - minus)  # x.Q(x), x.C(x)
    disc = b * b - 4.0 * a * c
    if c != 0.0 and disc >= 0.0:
        roots = [(-b + r * np.sqrt(disc)) / (2.0 * c) for r in (1.0, -1.0)]
        signed = [s for s in roots if np.sign(s) == sign]
        if signed:
            return min(signed, key=abs)
    return sign * np.sqrt(max(-a / c if c else 0.0, 1e-12))


@_program_store.stored
def _correct_at(solver, problem, guess, speed):
    e_p = jnp.zeros_like(guess).at[-1].set(1.0)
    x, ok, steps, _, _ = correct_on_hyperplane(solver, problem, guess, e_p, speed, None)
    return x, ok, steps


@_program_store.stored
def _tangent_at(solver, problem, x, reference):
    return branch_tangent(solver, problem, x, reference, None)[0]


def _hermite(xa, ta, xb, tb, speed):
    """The point where `p = speed` on the cubic Hermite arc from `(xa, ta)` to `(xb, tb)`,
    or None."""
    chord = float(np.linalg.norm(xb - xa))
    sig = np.linspace(0.0, 1.0, 401)[:, None]
    h00 = 2 * sig**3 - 3 * sig**2 + 1
    h10 = sig**3 - 2 * sig**2 + sig
    h01 = -2 * sig**3 + 3 * sig**2
    h11 = sig**3 - sig**2
    arc = h00 * xa + h10 * chord * ta + h01 * xb + h11 * chord * tb
    g = arc[:, -1] - speed
    idx = np.nonzero(np.sign(g[:-1]) != np.sign(g[1:]))[0]
    hit = np.nonzero(g == 0.0)[0]
    if hit.size:
        return arc[hit[0]]
    if not idx.size:
        return None
    i = idx[0]
    w = g[i] / (g[i] - g[i + 1])
    return arc[i] + w * (arc[i + 1] - arc[i])


def _sample(solver, problem, branch: Branch, speeds):
    """`[(speed, x, ok, steps)]` at every crossing of each speed, in arclength order."""
    xs = np.concatenate([branch.states, branch.parameter[:, None]], axis=1)
    ts = np.asarray(branch.tangents)
    # Split the segments at the folds: within a piece the parameter is monotone.
    nodes = [(k, 0.0, xs[k], ts[k]) for k in range(len(xs))]
    for e in branch.events_named("fold"):
        x = np.concatenate([np.asarray(e.state), [e.parameter]])
        t = np.asarray(_tangent_at(solver, problem, x, ts[e.index]))
        nodes.append((e.index, float(ts[e.index] @ (x - xs[e.index])), x, t))
    nodes.sort(key=lambda nd: (nd[0], nd[1]))
    found = []
    reached = np.zeros(len(speeds), bool)
    last = len(nodes) - 2
    for j, ((_, _, xa, ta), (_, _, xb, tb)) in enumerate(zip(nodes[:-1], nodes[1:])):
        pa, pb = xa[-1], xb[-1]
        if pa == pb:
            continue
        for i, v in enumerate(speeds):
            f = (v - pa) / (pb - pa)
            if not (f >= -1e-9 and (f < 1.0 - 1e-9 or (j == last and f <= 1.0 + 1e-9))):
                continue
            if abs(f) <= 1e-9:
                guess = xa
            elif abs(f - 1.0) <= 1e-9:
                guess = xb
            else:
                guess = _hermite(xa, ta, xb, tb, v)
                if guess is None:
                    guess = xa + f * (xb - xa)
            guess = np.array(guess)
            guess[-1] = v
            x, ok, steps = _correct_at(solver, problem, guess, np.asarray(v, guess.dtype))
            x = np.asarray(x)
            # Newton must stay on this branch: within the segment's chord of the guess.
            chord = float(np.linalg.norm(xb - xa))
            ok = bool(ok) and float(np.linalg.norm(x - guess)) <= chord
            found.append((j, f, i, v, x, ok, int(steps)))
            reached[i] = True
    found.sort(key=lambda s: (s[0], s[1]))
    out = [(v, x, ok, steps) for (_, _, _, v, x, ok, steps) in found]
    n1 = xs.shape[1]
    out += [(v, np.full(n1, np.nan), False, 0) for i, v in enumerate(speeds) if not reached[i]]
    return out


@with_throw
def equilibrium_branch(
    model, speeds=None, *, mode: int = 0, sign: int = 1, rtol: float = 1e-11, atol: float = 1e-12,
    max_steps: int = 50, ds: float | None = None, max_points: int = 2000,
    v_min: float | None = None,
) -> EquilibriumBranch:
    """Static states born at divergence speed number `mode`, continued in speed.

    Starts from the normal form's root of sign `sign` at the first speed (module
    docstring) and follows the branch by pseudo-arclength continuation, through
    folds, up to the last speed.

    **Arguments:**

    - `model`: a conservative `ReducedModel` with von Karman terms.
    - `speeds`: ascending speeds above the divergence speed (m/s) at which to sample
      the branch; default: the continuation points from `1.0001 V_d` to `1.5 V_d`.
    - `mode`: which divergence speed (0 = the first).
    - `sign`: `+1` or `-1`, the root of the normal form to follow (for a flat plate,
      the member of the symmetric pair).
    - `rtol`, `atol`, `max_steps`: Newton settings of every corrector (state in
      thicknesses, speed in m/s).
    - `ds`: initial arclength step (m/s and `theta / h`); default 1/50 of the range.
    - `max_points`: most continuation points.
    - `v_min`: lower speed bound of the continuation (m/s, default the first
      speed); lower it to follow a shell's snap-through that folds back below it.

    **Returns:** an `EquilibriumBranch`; samples whose Newton solve failed, or that
    the continuation did not reach (see `result`), have `converged = False`.

    **Raises:** `ValueError` if the model has no nonlinear terms or is not conservative,
    `mode` is out of range, or `speeds` is not ascending above the divergence speed.
    """
    if getattr(model, "nonlinear", None) is None:
        raise ValueError(
            "`model` has no von Karman terms: build it with reduced_model(linear, "
            "vonkarman_terms(...)) to find buckled states."
        )
    if sign not in (1, -1):
        raise ValueError(f"`sign` must be +1 or -1, got {sign!r}.")
    vdiv, shapes = divergence_modes(model)
    finite = np.isfinite(vdiv)
    if not 0 <= mode < finite.sum():
        raise ValueError(
            f"`mode` must be in [0, {finite.sum()}) (the model has {finite.sum()} "
            f"divergence speeds), got {mode}."
        )
    vd = float(vdiv[mode])
    requested = speeds is not None
    if speeds is None:
        speeds = vd * np.array([1.0001, 1.5])
    speeds = np.asarray(speeds, dtype=float)
    if speeds.ndim != 1 or speeds.size == 0 or np.any(np.diff(speeds) <= 0):
        raise ValueError("`speeds` must be a non-empty ascending 1-D array (m/s).")
    if speeds[0] <= vd:
        raise ValueError(
            f"`speeds` must start above the divergence speed {vd:.6g} m/s, got {speeds[0]}."
        )
    max_steps = check_count("max_steps", max_steps, "Newton steps")
    v_lo, v_hi = float(speeds[0]), float(speeds[-1])
    if v_min is None:
        v_min = v_lo
    check_nonnegative("v_min", v_min, "m/s")
    if not v_min <= v_lo:
        raise ValueError(
            f"`v_min` ({v_min} m/s) must not exceed the first speed ({v_lo} m/s): it is "
            "the lower bound of the continuation."
        )
    span = max(v_hi - v_lo, 1e-3 * vd)
    ds = span / 50.0 if ds is None else float(ds)

    x = shapes[:, mode]
    x = x / np.max(np.abs(x))
    q0 = _normal_form_start(model, x, v_lo, sign) * x

    problem = EquilibriumProblem(model)
    solver = PseudoArclength(rtol=rtol, atol=atol, max_newton_steps=max_steps)
    linear = model.linear
    branch = continuation(
        problem, q0, v_lo, ds=ds, ds_min=1e-9 * span, ds_max=max(ds, span / 20.0),
        p_min=float(v_min), p_max=max(v_hi, v_lo + 1e-9 * vd), max_points=max_points,
        direction=1, solver=solver, onset=onset_kind(linear.damped, linear.conservative),
    )
    length = float(model.length)
    if requested:
        v, xs, ok, steps = (np.array(c) for c in zip(*_sample(solver, problem, branch, speeds)))
    else:
        v = branch.parameter
        xs = np.concatenate([branch.states, v[:, None]], axis=1)
        ok = np.ones(v.size, bool)
        steps = branch.newton_steps
    q = xs[:, :-1]
    # a branch that falls onto the flat state (a shell's transcritical crossing) is
    # not a buckled state
    trivial = ok & (np.max(np.abs(q), axis=1) < _TRIVIAL)
    ok = ok & ~trivial
    nr, nc = np.full(v.size, -1), np.full(v.size, -1)
    if ok.any():
        counts = _counts(model, v[ok], q[ok])
        nr[ok] = [c[0] for c in counts]
        nc[ok] = [c[1] for c in counts]
    theta = np.where(ok[:, None], q * length, np.nan)
    return EquilibriumBranch(
        speeds=v, theta=theta,
        max_deflection=np.where(ok, max_deflection(np.nan_to_num(theta), linear.modes), np.nan),
        real_unstable=nr, complex_unstable=nc, stable=ok & (nr == 0) & (nc == 0),
        newton_steps=steps, converged=ok, divergence_speed=vd, branch=branch,
        result=RESULTS.spurious_root if trivial.any() else branch.result, length=length,
        modes=linear.modes, sign=sign,
    )
