"""Critical points: Newton on the defining systems against bisection on sweeps,
and one gradient of the flutter speed against finite differences.

Seed plate in water, Ns = 3, N1 = 8 (the sizes the tests use, for speed).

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
import pathlib
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jaxplate as jp  # noqa: E402
from jaxplate._sensitivity import finite_difference  # noqa: E402
from jaxplate._stability import _counts, eigenvalue_sweep  # noqa: E402

OUT = pathlib.Path(__file__).parent / "results"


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


def main():
    plate = jp.Plate()
    water = jp.PotentialFlow(modes=8)
    model = jp.linear_model(plate, water, 3)
    coarse = jp.stability_map(model, 800.0, num=41, rtol=1e-3)
    t = [t for t in coarse.transitions if t.kind == "flutter"][0]
    step = 800.0 / 40
    lo, hi = t.speed - step, t.speed + step  # the sweep's bracket
    omega = float(model.reference_frequency)
    assert _counts(eigenvalue_sweep(model, [lo])[0], omega) != _counts(
        eigenvalue_sweep(model, [hi])[0], omega)
    (v_bis, nbis), t_bis = timed(lambda: bisect(model, lo, hi, 1e-10))
    guess_w = t.frequency

    def newton():
        p = jp.solve_critical_point(model, "coupled_mode_flutter", 0.5 * (lo + hi), guess_w)
        return float(p.speed), int(p.num_steps), p

    (v_new, nnew, point), t_new = timed(newton)
    assert abs(v_new - v_bis) / v_new < 2e-10, (v_new, v_bis)
    part1 = {"bisection_seconds": t_bis, "bisection_steps": nbis, "newton_seconds": t_new,
             "newton_steps": nnew, "speed_newton": v_new, "speed_bisection": v_bis,
             "relative_difference": abs(v_new - v_bis) / v_new,
             "newton_residuals": np.asarray(point.residual_history).tolist()}
    print(part1, flush=True)

    params = jp.parameters_of(plate, water)
    f = jp.critical_speed_function(point, water, 3)
    grad = jax.grad(f)
    t0 = time.perf_counter()
    g = grad(params)
    t_grad_first = time.perf_counter() - t0
    g, t_grad = timed(lambda: jax.block_until_ready(grad(params)), repeats=3)
    ad = np.array([float(g[k]) for k in params])
    fd_rows = []
    for rel in (1e-4, 1e-6, 1e-8):
        t0 = time.perf_counter()
        fd = np.array([finite_difference(f, params, k, rel_step=rel) for k in params])
        secs = time.perf_counter() - t0
        err = np.abs(fd - ad) / np.abs(ad)
        fd_rows.append({"rel_step": rel, "seconds": secs, "max_rel_error_vs_ad": float(err.max()),
                        "per_parameter_error": dict(zip(params, err.tolist()))})
        print(fd_rows[-1], flush=True)
    part2 = {"parameters": list(params), "ad_gradient": dict(zip(params, ad.tolist())),
             "ad_seconds": t_grad, "ad_first_call_seconds": t_grad_first,
             "finite_differences": fd_rows}
    OUT.mkdir(exist_ok=True)
    (OUT / "critical.json").write_text(json.dumps({"flutter_point": part1, "gradient": part2},
                                                  indent=2))
    lines = [
        "# Critical points: Newton against bisection; AD gradient against finite differences",
        "",
        "Seed plate in water, Ns = 3, N1 = 8. Warm times (after compilation), min of repeats.",
        "",
        "| flutter onset to 1e-10 | seconds | steps |",
        "|---|---:|---:|",
        f"| bisection on the unstable count | {t_bis:.3f} | {nbis} eigen-solves |",
        f"| Newton on the Hermitian fold | {t_new:.3f} | {nnew} Newton steps |",
        "",
        f"Both give V_f = {v_new:.12g} m/s "
        f"(relative difference {part1['relative_difference']:.1e}); "
        f"Newton residuals {', '.join(f'{r:.1e}' for r in part1['newton_residuals'])}.",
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
    (OUT / "critical.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
