"""The bifurcation diagram: what exists past the onset of instability, and where.

One call assembles the seed's Fig. 2 from the analyses that own each part (the fields
of `BifurcationDiagram`); where no cycle exists the diagram says why in `notes`.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._physics.basis import max_deflection
from .._solution import RESULTS, result_message, result_name
from .critical import critical_points
from .cycle_continuation import continue_periodic_orbits
from .equilibria import equilibrium_branch
from .hopf_manifold import hopf_manifold
from .nonlinear_mode import nonlinear_mode
from .normal_form import hopf_verdict
from .periodic import (
    backbone,
    dominant_mode,
    limit_cycle,
    limit_cycle_of,
    settle,
    system_periodic_orbit,
)
from .stability import stability_map

_NO_CYCLES_DAMPED = (
    "no limit cycle: the fluid model is conservative-gyroscopic (the flow load does no "
    "work), so the undamped model's energy H is conserved and with structural damping "
    "it decreases at the rate theta'^T C theta' on every motion; a periodic orbit would "
    "need theta' = 0 throughout, so every motion ends on an equilibrium (flat or "
    "buckled). Self-sustained vibrations need a non-conservative fluid model (piston "
    "theory, --fluid piston)."
)
_NO_CYCLES_UNDAMPED = (
    "no limit cycle: the fluid model is conservative-gyroscopic and undamped, so it "
    "has no Hopf point (its onsets are divergence and coupled-mode flutter, a Krein "
    "collision) and its periodic orbits form neutral families, one per energy, not "
    "attractors: see the backbone. Self-sustained vibrations need a non-conservative "
    "fluid model (piston theory, --fluid piston)."
)

_COALESCENCE = (
    "no Hopf point: the onset is a coalescence (an undamped non-conservative model: "
    "a non-semisimple double eigenvalue), where the Hopf normal form degenerates and "
    "no cycle branch is followed here. Add damping (piston theory's aerodynamic "
    "damping, i.e. drop --no-aero-damping, or --damping-ratio) for a generic Hopf point."
)


class BifurcationDiagram(eqx.Module):
    """The pieces of a bifurcation diagram (`bifurcation_diagram`), in SI units.

    **Fields:**

    - `parameter`: `"lambda"` (non-conservative fluid: drawn against the dynamic
      pressure parameter) or `"speed"` (m/s).
    - `stability`: the `StabilityMap` of the flat state.
    - `critical`: dicts of the Newton-refined critical points.
    - `hopf_points`: dicts of the Hopf verdicts (`HopfVerdict.to_dict`).
    - `manifold`: the `HopfManifold` of the first supercritical Hopf point, or None.
    - `nonlinear_mode`: `{order: {"lambda", "max_deflection", "residual", "change",
      "valid_to"}}`, the manifold's amplitude curves (NaN from where the error estimate
      reaches `tolerance`), their estimates, and the largest valid `lambda` (None: not
      valid at the first sample).
    - `seed_mode`: the same for the seed's graph-style mode (`nonlinear_mode`, built at
      each speed; no residual).
    - `tolerance`: the error-estimate tolerance of the curves.
    - `limit_cycles`: the exact cycles (`LimitCycle`) at the `cycles` values of
      `lambda`, in branch order.
    - `cycle_events`: dicts of the events on the cycle branch: `kind` (`fold`: a stable
      and an unstable cycle meet; `branch_point`: a real multiplier through +1;
      `period_doubling`: through -1; `torus`: a complex pair), the located `lambda` and
      `speed`, the bracketing points (`lambda_from`, `lambda_to`, `speed_from`,
      `speed_to`), `stabilises` and the multiplier nearest the unit circle.
    - `direct_integration`: dicts of the settled direct integrations (rhombs).
    - `equilibria`: `EquilibriumBranch`es of buckled states.
    - `backbone`: the `Backbone` of an undamped conservative model, or None.
    - `notes`: what exists and what does not, in words.
    - `result`: `successful`, or the first failure of a part (its note says which).
    """

    parameter: str = eqx.field(static=True)
    stability: object
    critical: list
    hopf_points: list
    manifold: object
    nonlinear_mode: dict
    seed_mode: dict
    tolerance: float
    limit_cycles: list
    cycle_events: list
    direct_integration: list
    equilibria: list
    backbone: object
    notes: list
    lambda_of_speed: object
    length: float
    result: RESULTS

    def to_dict(self) -> dict:
        """Plain-Python form for JSON."""
        cycles = [{**c.to_dict(), "lambda": float(self.lambda_of_speed(c.speed))}
                  for c in self.limit_cycles]
        return {
            "parameter": self.parameter,
            "stability_intervals": [i.to_dict() for i in self.stability.intervals],
            "critical_points": self.critical,
            "hopf_points": self.hopf_points,
            "nonlinear_mode": _curves_dict(self.nonlinear_mode),
            "seed_mode": _curves_dict(self.seed_mode),
            "tolerance": self.tolerance,
            "normal_form": None if self.manifold is None else self.manifold.to_dict(),
            "limit_cycles": cycles,
            "cycle_events": self.cycle_events,
            "direct_integration": self.direct_integration,
            "equilibria": [b.to_dict() for b in self.equilibria],
            "backbone": None if self.backbone is None else self.backbone.to_dict(),
            "notes": self.notes,
            "result": result_name(self.result),
            "units": {"speed": "m/s", "max_deflection": "m", "frequency": "Hz",
                      "lambda": "the fluid's nondimensional dynamic pressure"},
        }


def _finite(xs) -> list:
    return [float(x) if np.isfinite(x) else None for x in np.asarray(xs, float)]


def _curves_dict(curves) -> dict:
    return {str(k): {"lambda": _finite(v["lambda"]), "max_deflection_m":
                     _finite(v["max_deflection"]), "residual": _finite(v["residual"]),
                     "change": _finite(v["change"]), "valid_to": v["valid_to"]}
            for k, v in curves.items()}


def mode_curves(model, grid, orders, tolerance: float) -> dict:
    """`{order: {"lambda", "max_deflection", "residual", "change", "valid_to"}}` of a
    `HopfManifold` or `NonlinearMode` on `grid`, each cut where its error estimate
    (residual and change from the next lower order; the residual alone at order 3)
    reaches `tolerance`."""
    out = {}
    for order in sorted(int(o) for o in orders):
        est = model.error_estimate(grid, order)
        md = np.asarray(model.max_deflection(grid, order), float)
        res, change = (np.asarray(est[k], float) for k in ("residual", "change"))
        bad = ~((res if order == 3 else np.maximum(res, change)) < tolerance) | ~np.isfinite(md)
        stop = int(np.argmax(bad)) if np.any(bad) else len(grid)
        out[order] = {"lambda": grid,
                      "max_deflection": np.where(np.arange(len(grid)) < stop, md, np.nan),
                      "residual": res, "change": change,
                      "valid_to": float(grid[stop - 1]) if stop > 0 else None}
    return out


def _equilibria(rom, v_top, num) -> tuple[list, list]:
    notes = []
    if not rom.linear.conservative:
        return [], notes
    vd = float(rom.linear.divergence_speeds()[0])
    if not np.isfinite(vd) or vd >= v_top * 0.999:
        return [], notes
    speeds = vd + (v_top - vd) * np.linspace(0.01, 1.0, num) ** 2
    branches = [equilibrium_branch(rom, speeds, sign=s, v_min=0.5 * vd) for s in (1, -1)]
    bad = [b for b in branches if not np.any(b.converged)]
    if bad:
        notes.append("buckled states: " + result_message(bad[0].result))
    return branches, notes


def bifurcation_diagram(
    rom, v_max: float, *, v_min: float = 0.0, num: int = 201, orders=(3, 5, 7),
    tolerance: float = 0.01, mode_points: int = 25, seed_orders=(), cycles: int = 12,
    cycle_lambda_max: float | None = None, rhombs: int = 3, equilibrium_points: int = 30,
    backbone_amplitudes=None, progress=None,
) -> BifurcationDiagram:
    """The bifurcation diagram of the reduced model `rom` on `[v_min, v_max]` m/s.

    **Arguments:**

    - `rom`: a `ReducedModel` with von Karman terms.
    - `v_max`, `v_min`, `num`: the speed sweep of the flat state.
    - `orders`: orders of the nonlinear mode's amplitude curves (odd, >= 3).
    - `tolerance`: each curve is kept up to the first sample where its error
      estimate (the invariance residual along the predicted cycle over `|F|`, or
      the relative change from the next lower order) reaches it; `mode_points`:
      samples of the curves.
    - `seed_orders`: orders of the seed's graph-style mode to draw beside them
      (default none: each sample builds a mode).
    - `cycles`: `lambda` values, spaced quadratically from just past the Hopf point
      to `cycle_lambda_max` (default: the smaller of `lambda(v_max)` and `1.5
      lambda_cr`), where the continued branch's cycles are reported (every crossing).
    - `rhombs`: direct integrations started at half the predicted amplitude on the
      lowest order's mode at that many of the cycles' speeds, run until they settle.
    - `equilibrium_points`: samples of each buckled branch (conservative models).
    - `backbone_amplitudes`: master-mode amplitudes (m) of the backbone of an
      undamped conservative model, at half its first divergence speed; default
      twelve from `0.05 h` to `1.2 h`.
    - `progress`: optional callable `progress(message)`.

    **Returns:** a `BifurcationDiagram`.
    """
    if not 0 < tolerance < 1:
        raise ValueError(f"`tolerance` must be in (0, 1) (a relative error), got {tolerance!r}.")
    say = progress if progress is not None else (lambda msg: None)
    lin = rom.linear
    conservative, damped = bool(lin.conservative), lin.damped

    def lam_of(v):
        return float(lin.dynamic_pressure_parameter(v))

    say("stability map of the flat state")
    smap = stability_map(lin, v_max, v_min=v_min, num=num)
    say("critical points (Newton)")
    cps = critical_points(lin, stability=smap)
    critical = [{"transition": t.kind, **p.to_dict(), "lambda": lam_of(float(p.speed))}
                for t, p in cps if p is not None]
    notes, result = [], RESULTS.successful
    hopf_points, first_super = [], None
    for _, p in cps:
        if p is None or p.kind != "hopf" or not bool(p.converged):
            continue
        verdict = hopf_verdict(rom, p)
        hopf_points.append(verdict.to_dict())
        if verdict.supercritical and first_super is None:
            first_super = (p, verdict)
    manifold, curves, seed_curves, found, events, rhomb_rows = None, {}, {}, [], [], []
    if first_super is None:
        if not hopf_points:
            coalescence = any(p["kind"] == "coalescence_flutter" for p in critical)
            notes.append(_NO_CYCLES_DAMPED if (conservative and damped) else
                         _NO_CYCLES_UNDAMPED if conservative else
                         _COALESCENCE if coalescence else
                         "no Hopf point on this speed range: no limit cycle born here; "
                         "raise the top of the range.")
        else:
            notes.append("every Hopf point is subcritical: the cycles born there are "
                         "unstable and the motion jumps to a large-amplitude state "
                         "(not continued here).")
    else:
        point, verdict = first_super
        lam_c = verdict.lambda_cr
        say(f"nonlinear mode to order {max(orders)} at the Hopf point (lambda = {lam_c:.6g})")
        manifold = hopf_manifold(rom, point, order=max(orders))
        lam_top = (min(lam_of(v_max), 1.5 * lam_c) if cycle_lambda_max is None
                   else float(cycle_lambda_max))
        if not lam_top > lam_c:
            raise ValueError(f"`cycle_lambda_max` = {lam_top:.6g} must exceed the Hopf "
                             f"point's lambda_cr = {lam_c:.6g}.")
        grid = lam_c + (lam_top - lam_c) * np.linspace(0.0, 1.0, mode_points + 1)[1:] ** 2
        curves = mode_curves(manifold, grid, orders, tolerance)
        if seed_orders:
            say(f"the seed's graph-style mode to order {max(seed_orders)} at each speed")
            seed = nonlinear_mode(rom, float(point.speed) * np.sqrt(grid[0] / lam_c),
                                  order=max(seed_orders))
            seed_curves = mode_curves(seed, grid, seed_orders, tolerance)
        lams = lam_c + (lam_top - lam_c) * (np.arange(1, cycles + 1) / cycles) ** 2
        found, events, stop = _cycle_branch(rom, manifold, float(point.speed), lams, say)
        if stop is not None:
            notes.append(stop[0])
            result = stop[1]
        picks = np.unique(np.linspace(0, len(found) - 1, rhombs).round().astype(int)) \
            if found and rhombs > 0 else []

        def deflection(zs):
            return max_deflection(np.atleast_2d(zs)[:, :rom.size] * float(rom.length), lin.modes)

        for i in picks:
            c = found[int(i)]
            lm = lam_of(c.speed)
            say(f"direct integration from the nonlinear mode at lambda = {lm:.6g}")
            # at half the cycle's amplitude on the lowest order's mode (its amplitude
            # law stays of the right size farthest from onset)
            start = manifold.point(lm, 0.5, min(orders))
            zs, _, elapsed, converged = settle(rom, c.speed, start)
            rhomb_rows.append({
                "speed": c.speed, "lambda": lm,
                "start_max_deflection_m": float(deflection(start)[0]),
                "settled_max_deflection_m": float(deflection(zs).max()),
                "cycle_max_deflection_m": float(c.max_deflection),
                "settling_time_s": elapsed, "settled": bool(converged),
            })
    equilibria, eq_notes = _equilibria(rom, float(smap.speeds[-1]), equilibrium_points)
    notes += eq_notes
    bb = None
    if conservative and not damped:
        vd = float(lin.divergence_speeds()[0])
        vb = 0.5 * vd if np.isfinite(vd) else 0.0
        amps = (np.linspace(0.05, 1.2, 12) * float(rom.length) if backbone_amplitudes is None
                else np.asarray(backbone_amplitudes, float))
        say(f"backbone at {vb:.6g} m/s")
        bb = backbone(rom, vb, amps)
        if result_name(bb.result) != "successful":
            notes.append("backbone: " + result_message(bb.result))
    return BifurcationDiagram(
        parameter="speed" if conservative else "lambda", stability=smap, critical=critical,
        hopf_points=hopf_points, manifold=manifold, nonlinear_mode=curves,
        seed_mode=seed_curves, tolerance=float(tolerance),
        limit_cycles=found, cycle_events=events, direct_integration=rhomb_rows,
        equilibria=equilibria, backbone=bb, notes=notes, lambda_of_speed=lam_of,
        length=float(rom.length), result=result,
    )


class _CycleField(eqx.Module):
    """The vector field of `rom` in `p = lambda / lambda_cr`: `V = V_H sqrt(p)`."""

    rom: object
    hopf_speed: float

    def __call__(self, t, z, p):
        return self.rom.vector_field(t, z, self.hopf_speed * jnp.sqrt(p))


def _cycle_branch(rom, manifold, vh, targets, say, max_points: int = 200):
    """The cycle branch from the Hopf point at `vh` (m/s), continued from the nonlinear
    mode's cycle at `targets[0]`, and its cycles at every crossing of each `lambda` of
    `targets`: `(cycles in branch order, event dicts, None or (note, result))`."""
    lam_c = manifold.lambda_cr
    n, total = rom.size, len(targets)
    say(f"limit cycle 1/{total} at lambda = {targets[0]:.6g}")
    try:
        first = limit_cycle(rom, vh * np.sqrt(targets[0] / lam_c),
                            guess=manifold.cycle_guess(targets[0]))
    except (ValueError, eqx.EquinoxRuntimeError) as e:
        return [], [], (f"no limit cycle near the Hopf point: {str(e).splitlines()[0]}",
                        RESULTS.nonfinite)
    if result_name(first.result) != "successful":
        return [], [], (f"no limit cycle near the Hopf point: {result_message(first.result)}",
                        first.result)
    p_top = targets[-1] / lam_c
    say(f"limit-cycle branch by pseudo-arclength continuation to lambda = {targets[-1]:.6g}")
    problem, branch = continue_periodic_orbits(
        _CycleField(rom, vh), first.orbit, targets[0] / lam_c,
        section=n + dominant_mode(first.orbit.states, n), ds=0.02, p_min=1.0, p_max=p_top,
        max_points=max_points)
    ps, us = np.asarray(branch.parameter), np.asarray(branch.states)
    found, stop = [first], None
    for lam in targets[1:]:
        p = lam / lam_c
        for i in np.flatnonzero((ps[:-1] - p) * (ps[1:] - p) <= 0):
            if ps[i] == ps[i + 1] or (i > 0 and ps[i] == p):
                continue  # a crossing counted once
            say(f"limit cycle {len(found) + 1}/{total} at lambda = {lam:.6g}")
            w = (p - ps[i]) / (ps[i + 1] - ps[i])
            u = (1 - w) * us[i] + w * us[i + 1]
            # `limit_cycle`'s own shooting program: the field of `rom` at the speed of `p`
            orbit = system_periodic_orbit(rom, vh * np.sqrt(p), problem.initial_state(u),
                                          float(u[-1]), section=problem.section,
                                          num_saves=257)
            if result_name(orbit.result) != "successful":
                stop = stop or (f"limit cycle at lambda = {lam:.6g}: "
                                f"{result_message(orbit.result)}", orbit.result)
                continue
            found.append(limit_cycle_of(rom, vh * np.sqrt(p), orbit))
    if result_name(branch.result) != "left_parameter_range" and stop is None:
        stop = (f"limit-cycle branch stopped at lambda = {ps[-1] * lam_c:.6g}: "
                f"{result_message(branch.result)}", branch.result)
    events = []
    for e in branch.events:
        k, lam = e.index, float(e.parameter) * lam_c
        mult = problem.multipliers(np.asarray(e.state), e.parameter)
        lead = mult[np.argmin(np.abs(np.abs(mult) - 1.0))]
        events.append({"kind": e.name, "lambda": lam, "lambda_from": float(ps[k] * lam_c),
                       "lambda_to": float(ps[k + 1] * lam_c),
                       "speed": float(vh * np.sqrt(e.parameter)),
                       "speed_from": float(vh * np.sqrt(ps[k])),
                       "speed_to": float(vh * np.sqrt(ps[k + 1])),
                       "stabilises": bool(branch.stable[k + 1]),
                       "multiplier": [float(lead.real), float(lead.imag)]})
    return found, events, stop

