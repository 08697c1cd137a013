"""Floquet multipliers against the weight of the tangents in the variational
equations' error norm (`shooting._TANGENTS`): their error and the steps it costs.

Panel: the README's supersonic square panel of `bench_limit_cycle.py` (aluminium
0.5 x 0.5 x 0.001 m, piston theory at M = 2, mass ratio 0.1, undamped), its stable
cycle at 1.02 times the Hopf speed (`limit_cycle` with its defaults), at (12, 1) and
(12, 3) modes. One period of `Flow.linearised` from the cycle's start, at the
integrator tolerances `rtol` 1e-10 (the default) and 1e-8 (`atol = rtol / 100`),
for each weight: 0 (the orbit's error alone, before 6b45ede), 1e-4, 1e-3 and 1e-2
(the default). Reference: the same period at `rtol = 1e-12` with weight 1 (the
tangents at the orbit's tolerances). Error: the largest distance from a reference
multiplier to the nearest computed one; near the circle: the same over the
reference multipliers within 0.1 of the unit circle. Time: the least of 3 warm
calls of the jitted period.

Run: python benchmarks/bench_floquet_accuracy.py [--record]
"""

import json
import os
import platform
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy: the record says one

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optimistix as optx  # noqa: E402
from _output import output_dir  # noqa: E402

import jaxplate as jp  # noqa: E402
from jaxplate._analyses import shooting  # noqa: E402
from jaxplate._analyses.periodic import _field  # noqa: E402
from jaxplate._custom_types import as_real  # noqa: E402

CASES = {"(12,1)": (12, 1), "(12,3)": (12, 3)}
WEIGHTS = (0.0, 1e-4, 1e-3, 1e-2)
RTOLS = (1e-10, 1e-8)
REPEATS = 3


def cycle(modes):
    plate = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
    air = jp.PistonTheory(mach=2.0, rho=0.54)
    rom = jp.build(jp.Design(plate=plate, fluid=air), modes, nonlinear=True)
    cps = jp.critical_points(rom.linear, float(air.speed_for_lambda(plate, 900.0)), num=41)
    speed = 1.02 * float([p for _, p in cps if p is not None and p.kind == "hopf"][0].speed)
    c = jp.limit_cycle(rom, speed)
    return rom, speed, jnp.asarray(c.orbit.initial_state), float(c.orbit.period)


def period(rom, speed, z0, t, rtol, weight):
    """`(multipliers, accepted steps, rejected steps, warm seconds)` of one linearised
    period at `rtol` with the tangents' weight `weight`."""
    solve, stats = shooting.Flow._solve, {}

    def counted(self, rhs, y0, args, saveat, norm=optx.rms_norm):
        sol, result = solve(self, rhs, y0, args, saveat, norm)
        stats["steps"] = (sol.stats["num_accepted_steps"], sol.stats["num_rejected_steps"])
        return sol, result

    kept, shooting._TANGENTS, shooting.Flow._solve = shooting._TANGENTS, weight, counted
    try:
        flow = shooting.Flow(_field(rom), rtol, rtol / 100)
        run = jax.jit(lambda z: (flow.linearised(z, t, as_real(speed))[1], stats["steps"]))
        phi, steps = jax.block_until_ready(run(z0))
    finally:
        shooting._TANGENTS, shooting.Flow._solve = kept, solve
    warm = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        jax.block_until_ready(run(z0))
        warm.append(time.perf_counter() - start)
    mult = np.linalg.eigvals(np.asarray(phi)[:, :-1])
    return mult, int(steps[0]), int(steps[1]), min(warm)


def main():
    out = output_dir()
    record = {"machine": f"{platform.platform()}, {os.cpu_count()} CPU cores",
              "load_average_start": list(os.getloadavg()), "cases": {}}
    for case, modes in CASES.items():
        rom, speed, z0, t = cycle(modes)
        ref = period(rom, speed, z0, t, 1e-12, 1.0)[0]
        near = np.abs(np.abs(ref) - 1.0) < 0.1
        rows = []
        for rtol in RTOLS:
            for weight in WEIGHTS:
                mult, steps, rejected, warm = period(rom, speed, z0, t, rtol, weight)
                dist = np.abs(ref[:, None] - mult[None, :]).min(axis=1)
                rows.append({"rtol": rtol, "weight": weight, "steps": steps,
                             "rejected": rejected, "warm_s": warm,
                             "error": float(dist.max()), "error_near": float(dist[near].max())})
                print(case, rows[-1], flush=True)
        record["cases"][case] = {
            "states": int(z0.size), "reference_moduli": [float(np.abs(ref).min()),
                                                        float(np.abs(ref).max())],
            "near_circle": int(near.sum()), "rows": rows}
    record["load_average_end"] = list(os.getloadavg())
    (out / "floquet_accuracy.json").write_text(json.dumps(record, indent=1))
    (out / "floquet_accuracy.md").write_text(report(record))
    print(report(record))


def report(record):
    lines = ["# Floquet multipliers against the tangents' error weight", "",
             "`benchmarks/bench_floquet_accuracy.py` (module docstring for the method). "
             f"Machine: {record['machine']}; load average (1, 5, 15 min) "
             f"{', '.join(f'{x:.2f}' for x in record['load_average_start'])} at the start, "
             f"{', '.join(f'{x:.2f}' for x in record['load_average_end'])} at the end; one "
             "BLAS thread. Weight 1e-2 is the default (`shooting._TANGENTS`); 0 is the "
             "orbit's error alone.", ""]
    for case, data in record["cases"].items():
        lo, hi = data["reference_moduli"]
        lines += [f"## {case} modes ({data['states']} states)", "",
                  f"Reference multipliers' moduli {lo:.3f} to {hi:.3f}; "
                  f"{data['near_circle']} within 0.1 of the unit circle (the trivial one "
                  "included).", "",
                  "| rtol | weight | Dopri8 steps (rejected) | warm ms | largest error "
                  "| largest error near the circle |", "|---|---|---|---|---|---|"]
        for r in data["rows"]:
            lines.append(f"| {r['rtol']:.0e} | {r['weight']:g} | {r['steps']} "
                         f"({r['rejected']}) | {1e3 * r['warm_s']:.1f} | {r['error']:.1e} | "
                         f"{r['error_near']:.1e} |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
