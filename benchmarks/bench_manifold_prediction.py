"""One manifold prediction: `HopfManifold.max_deflection` at a new lambda, warm,
against a baseline checkout in the same run.

Panel: the README's supersonic square panel (aluminium 0.5 x 0.5 x 0.001 m, piston
theory at M = 2, mass ratio 0.1), undamped, 2 x 2 and 4 x 4 modes; the manifold of
`hopf_manifold(rom, hopf, order=7)` (masters chosen automatically). As
`bench_self_sustained.py` times it: one prediction at 1.3 lambda_cr (compiles), then
20 at 1.31 ... 1.5 lambda_cr, each a new lambda solved from the cycles solved before;
the least and the median of the 20. Each tree runs in a fresh process, alternating,
`--rounds` times (default 3); a row gives the least of the rounds' least times and
the median of their medians. The predictions of the two trees are compared: their
largest relative difference over the 20 lambda.

Run: python benchmarks/bench_manifold_prediction.py --base /tmp/jp_base [--record]
[--rounds 3]
"""

import json
import os
import subprocess
import sys

import numpy as np

WORKER = r"""
import json, sys, time
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import jaxplate as jp
plate = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
air = jp.PistonTheory(mach=2.0, rho=0.54)
design = jp.Design(plate=plate, fluid=air)
modes = int(sys.argv[1])
lin, rom = jp.build(design, modes), jp.build(design, modes, nonlinear=True)
cps = jp.critical_points(lin, float(air.speed_for_lambda(plate, 900.0)), num=41)
hopf = [p for _, p in cps if p is not None and p.kind == "hopf"][0]
manifold = jp.hopf_manifold(rom, hopf, order=7)
lam_c = manifold.lambda_cr
manifold.max_deflection(1.3 * lam_c)
times, values = [], []
for f in np.linspace(1.31, 1.5, 20):
    t = time.perf_counter()
    values.append(float(manifold.max_deflection(f * lam_c)))
    times.append(time.perf_counter() - t)
print(json.dumps({"times": times, "values": values}))
"""


def run(tree, modes):
    env = dict(os.environ, PYTHONPATH=tree, OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", WORKER, str(modes)], env=env, cwd="/tmp",
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    base = sys.argv[sys.argv.index("--base") + 1]
    rounds = int(sys.argv[sys.argv.index("--rounds") + 1]) if "--rounds" in sys.argv else 3

    def commit(tree):
        return subprocess.run(["git", "-C", tree, "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True).stdout.strip()

    trees = {"this tree": here, f"baseline {commit(base)}": base}
    load0 = os.getloadavg()
    runs = {(name, m): [] for name in trees for m in (2, 4)}
    for _ in range(rounds):
        for m in (2, 4):
            for name, tree in trees.items():
                runs[name, m].append(run(tree, m))
                r = runs[name, m][-1]
                print(f"{name:18s} {m}x{m}  least {1e3 * min(r['times']):.3f} ms  "
                      f"median {1e3 * np.median(r['times']):.3f} ms", flush=True)
    load1 = os.getloadavg()
    rows = []
    for m in (2, 4):
        vals = {name: np.array(runs[name, m][0]["values"]) for name in trees}
        new, old = vals["this tree"], vals[next(n for n in trees if n != "this tree")]
        diff = float(np.max(np.abs(new / old - 1)))
        for name in trees:
            rs = runs[name, m]
            rows.append({"modes": f"{m}x{m}", "tree": name,
                         "least_ms": 1e3 * min(min(r["times"]) for r in rs),
                         "median_ms": 1e3 * float(np.median([np.median(r["times"]) for r in rs])),
                         "largest_relative_difference": diff})
    for r in rows:
        print(r)
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _output import output_dir

    results = output_dir()
    with open(results / "manifold_prediction.json", "w") as f:
        json.dump({"load_start": load0, "load_end": load1, "rounds": rounds,
                   "rows": rows}, f, indent=2)
    lines = ["# One manifold prediction at a new lambda", "",
             f"`benchmarks/bench_manifold_prediction.py` (its docstring says what is "
             f"timed); {rounds} alternating rounds of fresh processes, one BLAS thread. "
             f"Load average (1, 5, 15 min) at the start and the end: "
             f"{[round(x, 2) for x in load0]}, {[round(x, 2) for x in load1]}.", "",
             "| modes | tree | least ms | median ms | largest relative difference of "
             "the predictions |", "|---|---|---|---|---|"]
    lines += [f"| {r['modes']} | {r['tree']} | {r['least_ms']:.3f} | {r['median_ms']:.3f} "
              f"| {r['largest_relative_difference']:.1e} |" for r in rows]
    with open(results / "manifold_prediction.md", "w") as f:
        f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
