"""The core refactor (issue 7) against the code before it, in the same run.

Each version runs in its own fresh Python process (so compile times are cold),
importing jaxplate from a git worktree: the baseline commit (`--baseline`,
default the last commit before the refactor) and this checkout. On the seed plate
(`Ns = 4`, `N1 = 16`), each task is timed cold (first call: tracing, compilation
and run) and warm (minimum of `--repeats` further calls), and its answer is
compared (to 1e-9 relative), so a row is comparable only when the answers agree:

- `linear_model`: kernel integrals, fluid and structural matrices;
- `stability_map`: the default 201-speed sweep with transitions bisected;
- `track_branches`: mode tracking on the map's grid;
- `critical_points`: Newton on every transition of the map;
- `simulate`: 200 periods of the nonlinear ROM at 300 m/s (Dopri8, rtol 1e-8);
- `equilibrium_branch`: the buckled branch past the first divergence;
- `jaxplate run`: the default job end to end (a subprocess, wall time).

Usage: `python benchmarks/bench_core.py [--baseline COMMIT] [--repeats 3] [--record]`.
Results go to a scratch folder unless `--record` is given, then to
`benchmarks/results/core.{json,md}`.
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
BASELINE = "a3acb20"

WORKER = r'''
import json, sys, time
sys.path.insert(0, sys.argv[1])
repeats = int(sys.argv[2])
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import jaxplate as jp

out = {"jaxplate_file": jp.__file__}


def timed(name, fn, answer):
    t0 = time.perf_counter()
    value = fn()
    cold = time.perf_counter() - t0
    warm = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        warm.append(time.perf_counter() - t0)
    out[name] = {"cold_s": cold, "warm_s": min(warm), "answer": answer(value)}
    return value


try:
    water = jp.PotentialFlow(rho=1000.0, circulation_modes=16)
except TypeError:  # before the refactor the circulation count was `modes`
    water = jp.PotentialFlow(rho=1000.0, modes=16)
plate = jp.Plate()
model = timed("linear_model", lambda: jp.linear_model(plate, water, 4),
              lambda m: float(m.divergence_speeds()[0]))
smap = timed("stability_map", lambda: jp.stability_map(model),
             lambda s: [round(t.speed, 6) for t in s.transitions])
timed("track_branches", lambda: jp.track_branches(model, smap.speeds),
      lambda tb: int(tb.num_branches))
timed("critical_points", lambda: jp.critical_points(model, stability=smap),
      lambda cps: [round(float(p.speed), 7) for _, p in cps if p is not None])
rom = jp.reduced_model(model, jp.vonkarman_terms(plate, 4))
n = rom.size
th0 = np.zeros(n)
th0[0] = 0.5 * float(plate.h)
f1 = float(model.natural_frequencies()[0]) / (2 * np.pi)
timed("simulate", lambda: jax.block_until_ready(
          jp.simulate(rom, 300.0, th0, 0 * th0, 200 / f1).theta),
      lambda th: float(np.abs(np.asarray(th)).max()))
timed("equilibrium_branch", lambda: jp.equilibrium_branch(rom),
      lambda b: float(np.asarray(b.max_deflection)[-1]))
print(json.dumps(out))
'''


def _worktree(commit: str, where: pathlib.Path) -> pathlib.Path:
    path = where / f"jaxplate-{commit}"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(path), commit],
                   check=True, capture_output=True)
    return path


def _run_version(src: pathlib.Path, repeats: int) -> dict:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-c", WORKER, str(src), str(repeats)],
                          capture_output=True, text=True, env=env, check=True)
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    # The default job end to end, through the CLI of that version.
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", f"import sys; sys.path.insert(0, {str(src)!r}); "
                        "from jaxplate.__main__ import *", "run", "--out", out],
                       capture_output=True, text=True, env=env, check=False)
        res["jaxplate run"] = {"cold_s": time.perf_counter() - t0, "warm_s": None,
                               "answer": None}
    return res


def _same(a, b, rtol=1e-9) -> bool:
    """Answers agree (numbers to `rtol` relative, lists entry by entry)."""
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y, rtol) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return abs(a - b) <= rtol * max(abs(a), abs(b))
    return a == b


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default=BASELINE)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--record", action="store_true",
                        help="write to benchmarks/results/ (default: a scratch folder)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = _worktree(args.baseline, pathlib.Path(tmp))
        try:
            results = {"baseline": _run_version(base, args.repeats),
                       "current": _run_version(ROOT, args.repeats)}
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)],
                           check=False, capture_output=True)
    rows = ["| task | baseline cold s | current cold s | baseline warm s | current warm s "
            "| same answer |", "|---|---:|---:|---:|---:|---|"]
    for task, b in results["baseline"].items():
        if not isinstance(b, dict):
            continue
        c = results["current"][task]

        def fmt(x):
            return "" if x is None else f"{x:.3g}"

        same = "yes" if _same(b["answer"], c["answer"]) else \
            f"no: {b['answer']} vs {c['answer']}"
        rows.append(f"| {task} | {fmt(b['cold_s'])} | {fmt(c['cold_s'])} | "
                    f"{fmt(b['warm_s'])} | {fmt(c['warm_s'])} | {same} |")
    table = "\n".join(rows)
    print(table)
    out_dir = ROOT / "benchmarks" / "results" if args.record else pathlib.Path(
        tempfile.mkdtemp(prefix="jaxplate-bench-"))
    (out_dir / "core.json").write_text(json.dumps(results, indent=2))
    (out_dir / "core.md").write_text(
        f"# Core refactor: baseline {args.baseline} against the current checkout\n\n"
        "2-core CPU, float64, seed plate Ns = 4, N1 = 16; cold = first call in a fresh "
        "process, warm = minimum of repeats.\n\n" + table + "\n")
    print(f"wrote {out_dir / 'core.md'}")


if __name__ == "__main__":
    main()
