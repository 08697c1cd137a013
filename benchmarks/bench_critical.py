"""Critical points: Newton on the defining systems against bisection on sweeps,
and one gradient of the flutter speed against finite differences.

Seed plate in water (Ns = 3, N1 = 8 and Ns = 6, N1 = 16) and a damped piston-theory
panel (Ns = 6, Hopf).

1. Flutter onset to 1e-10 relative: both start from the same coarse sweep (41
   speeds on [0, 800] m/s); bisection halves the bracketing interval of the
   unstable count (one eigen-solve of the first-order matrix per step), Newton
   solves the Hermitian fold (`solve_critical_point`). Warm times (compiled),
   minimum of 5; both answers checked against each other.
2. Gradient of the flutter speed with respect to all 7 parameters
   (h, a, b, E, nu, rho, rho_fluid): reverse-mode (implicit differentiation) against
   central finite differences (14 solves) at three step sizes; accuracy of finite
   differences measured against the AD gradient.

Run: python benchmarks/bench_critical.py   (about 3 minutes on 2 cores)
"""

import json
import time

import equinox as eqx
import jax
import jax.numpy as jnp

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _output import output_dir  # noqa: E402

import jaxplate as jp  # noqa: E402
from jaxplate._analyses.eigencounts import unstable_counts as _counts  # noqa: E402
from jaxplate._analyses.stability import eigenvalue_sweep  # noqa: E402


def bisect(model, lo, hi, rtol):
    omega = float(model.reference_frequency)
    c_lo = _counts(eigenvalue_sweep(model, [lo])[0], omega)
    steps = 0
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        c = _counts(eigenvalue_sweep(model, [mid])[0], omega)
        if c == c_lo:
            lo = mid
        else:
            hi = mid
        steps += 1
    return 0.5 * (lo + hi), steps


def timed(fn, repeats=5):
    out = fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def flutter_case(name, model, v_max, kind, transition_kind):
    """Bisection and Newton from the same coarse-sweep bracket (41 speeds)."""
    coarse = jp.stability_map(model, v_max, num=41, rtol=1e-3)
    t = [t for t in coarse.transitions if t.kind == transition_kind][0]
    step = v_max / 40
    lo, hi = t.speed - step, t.speed + step  # the sweep's bracket
    omega = float(model.reference_frequency)
    assert _counts(eigenvalue_sweep(model, [lo])[0], omega) != _counts(
        eigenvalue_sweep(model, [hi])[0], omega)
    (v_bis, nbis), t_bis = timed(lambda: bisect(model, lo, hi, 1e-10))

    def newton():
        p = jp.solve_critical_point(model, kind, 0.5 * (lo + hi), t.frequency)
        return float(p.speed), int(p.num_steps), p

    (v_new, nnew, point), t_new = timed(newton)
    assert bool(point.converged)
    row = {"case": name, "modes": model.modes, "kind": kind, "bisection_seconds": t_bis,
           "bisection_steps": nbis, "newton_seconds": t_new, "newton_steps": nnew,
           "speed_newton": v_new, "speed_bisection": v_bis,
           "relative_difference": abs(v_new - v_bis) / v_new,
           "newton_residuals": np.asarray(point.residual_history).tolist()}
    print(row, flush=True)
    return row, point


def main():
    out = output_dir()
    plate = jp.Plate()
    water = jp.PotentialFlow(circulation_modes=8)
    model = jp.linear_model(plate, water, 3)
    rows = []
    row, point = flutter_case("seed, water", model, 800.0, "coupled_mode_flutter",
                              "coupled_mode_flutter")
    rows.append(row)
    big = jp.linear_model(plate, jp.PotentialFlow(circulation_modes=16), 6)
    rows.append(flutter_case("seed, water", big, 800.0, "coupled_mode_flutter",
                             "coupled_mode_flutter")[0])
    alu = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
    air = jp.PistonTheory(mach=2.0)
    hopf_model = jp.linear_model(alu, air, 6, damping_ratios=0.005)
    rows.append(flutter_case("piston, damped", hopf_model,
                             float(air.speed_for_lambda(alu, 800.0)), "hopf", "hopf")[0])
    part1 = rows

    design = jp.Design(plate, water)
    params = design.parameters()
    f = jp.critical_speed_function(point, design, 3)  # the Ns = 3 seed flutter point
    grad = jax.grad(f)
    t0 = time.perf_counter()
    g = grad(design)
    t_grad_first = time.perf_counter() - t0
    g, t_grad = timed(lambda: jax.block_until_ready(grad(design)), repeats=3)
    ad = np.array([float(v) for v in g.parameters().values()])

    def central(name, rel):
        getter = (lambda d: d.fluid.rho) if name == "rho_fluid" else (
            lambda d: getattr(d.plate, name))
        p0 = float(params[name])
        h = rel * abs(p0)
        up = float(f(eqx.tree_at(getter, design, jnp.asarray(p0 + h))))
        dn = float(f(eqx.tree_at(getter, design, jnp.asarray(p0 - h))))
        return (up - dn) / (2 * h)

    fd_rows = []
    for rel in (1e-4, 1e-6, 1e-8):
        t0 = time.perf_counter()
        fd = np.array([central(k, rel) for k in params])
        secs = time.perf_counter() - t0
        err = np.abs(fd - ad) / np.abs(ad)
        fd_rows.append({"rel_step": rel, "seconds": secs, "max_rel_error_vs_ad": float(err.max()),
                        "per_parameter_error": dict(zip(params, err.tolist()))})
        print(fd_rows[-1], flush=True)
    part2 = {"parameters": list(params), "ad_gradient": dict(zip(params, ad.tolist())),
             "ad_seconds": t_grad, "ad_first_call_seconds": t_grad_first,
             "finite_differences": fd_rows}
    (out / "critical.json").write_text(json.dumps({"onsets": part1, "gradient": part2},
                                                  indent=2))
    lines = [
        "# Critical points: Newton against bisection; AD gradient against finite differences",
        "",
        "Warm times (after compilation), min of repeats. Gradient: seed, Ns = 3, N1 = 8.",
        "",
        "Onset to 1e-10 relative from the same coarse-sweep bracket: bisection of the",
        "unstable count (one eigen-solve of the 2N x 2N first-order matrix per step)",
        "against Newton on the defining system (`solve_critical_point`, Python-level",
        "steps with the residual history, then one implicit-adjoint solve).",
        "",
        "| case | Ns | kind | bisection s (steps) | Newton s (steps) | V Newton | "
        "bisection - Newton |",
        "|---|---:|---|---:|---:|---:|---:|",
    ]
    for r in part1:
        lines.append(
            f"| {r['case']} | {r['modes']} | {r['kind']} | {r['bisection_seconds']:.3f} "
            f"({r['bisection_steps']}) | {r['newton_seconds']:.3f} ({r['newton_steps']}) | "
            f"{r['speed_newton']:.10g} | {r['relative_difference']:.1e} |"
        )
    lines += [
        "",
        "At a collision (coupled-mode flutter) bisection of the count reaches the onset to",
        "its bracket width; at a generic Hopf point the growth rate rises linearly and the",
        "count threshold (1e-6 omega_11) biases bisection, whatever its bracket width.",
        "Newton's point is exact: quadratic residuals, eigenvalue on the axis.",
        "",
        f"Gradient of V_f with respect to {len(params)} parameters: reverse-mode AD "
        f"(implicit differentiation) {t_grad:.2f} s warm ({t_grad_first:.1f} s first call, "
        "with compilation).",
        "",
        "| central differences, step | seconds (14 solves) | max relative error vs AD |",
        "|---:|---:|---:|",
    ]
    for r in fd_rows:
        lines.append(
            f"| {r['rel_step']:.0e} | {r['seconds']:.2f} | {r['max_rel_error_vs_ad']:.1e} |"
        )
    (out / "critical.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
