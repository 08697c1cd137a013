"""Warm time of one critical-point solve and of its elasticities, against a baseline
commit measured in the same run.

The seed plate in water at the default job's setting (`Ns, N1 = 4, 16`, sine
basis). For each variant (`baseline`: the code at `--baseline`, a `git worktree`
on `PYTHONPATH`; `new`: this checkout) a fresh process times, through the public
API only:

- `solve_critical_point` of the coupled-mode flutter point from 1 % above it
  (the frequency of the converged point as the guess), and of the first
  divergence from 1 % above it;
- `elasticities` of both points (every parameter of the `Design`);
- `critical_points` from an existing stability map (every transition).

Each is called once (compilation) and then timed `--repeats` times with
`block_until_ready`; the minimum is reported. Variants alternate, each run a few
times (`--rounds`), and the minimum over rounds is kept, so that both see the same
machine. The speeds and elasticities of both variants must agree (relative 1e-9)
before any time is reported. CPU load (the 1-minute load average) is recorded.

Run: `python benchmarks/bench_critical_core.py [--baseline b69d0c2] [--record]`.
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys

from _output import output_dir

ROOT = pathlib.Path(__file__).resolve().parent.parent

PROBE = r"""
import json, sys, time
import jax
jax.config.update("jax_enable_x64", True)
import jaxplate as jp
repeats = int(sys.argv[1])

def timed(fn):
    out = jax.block_until_ready(fn())
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return out, best

design = jp.Design(jp.Plate(), jp.PotentialFlow(circulation_modes=16))
model = jp.build(design, 4)
smap = jp.stability_map(model, 800.0)
cps, t_points = timed(lambda: jp.critical_points(model, stability=smap))
div = [p for t, p in cps if t.kind == "divergence"][0]
fl = [p for t, p in cps if t.kind == "coupled_mode_flutter"][0]
vd, vf, wf = float(div.speed), float(fl.speed), float(fl.frequency)
pf, t_flutter = timed(lambda: jp.solve_critical_point(model, "coupled_mode_flutter", 1.01 * vf, wf))
pd, t_div = timed(lambda: jp.solve_critical_point(model, "divergence", 1.01 * vd))
ef, t_el_flutter = timed(lambda: jp.elasticities(fl, design, 4))
ed, t_el_div = timed(lambda: jp.elasticities(div, design, 4))
print(json.dumps({
    "jaxplate": jp.__file__,
    "speeds": {"divergence": float(pd.speed), "flutter": float(pf.speed)},
    "converged": [bool(pf.converged), bool(pd.converged)],
    "newton_steps": {"divergence": int(pd.num_steps), "flutter": int(pf.num_steps)},
    "elasticities": {"divergence": {k: v["derivative"] for k, v in ed.items()},
                     "flutter": {k: v["derivative"] for k, v in ef.items()}},
    "seconds": {"solve_flutter": t_flutter, "solve_divergence": t_div,
                "elasticities_flutter": t_el_flutter, "elasticities_divergence": t_el_div,
                "critical_points": t_points},
}))
"""


def ensure_baseline(path: pathlib.Path, commit: str) -> None:
    if not (path / "jaxplate").is_dir():
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(path),
                        commit], check=True, capture_output=True)


def run(tree: pathlib.Path, repeats: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1",
           "JAXPLATE_NO_CACHE": "1"}
    out = subprocess.run([sys.executable, "-c", PROBE, str(repeats)], env=env, cwd=tree,
                         capture_output=True, text=True, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["jaxplate"].startswith(str(tree)), (result["jaxplate"], tree)
    result["load"] = os.getloadavg()[0]
    return result


def _agree(a: dict, b: dict, rtol=1e-9) -> None:
    for key in ("divergence", "flutter"):
        x, y = a["speeds"][key], b["speeds"][key]
        assert abs(x - y) <= rtol * abs(y), (key, x, y)
        for name, g in a["elasticities"][key].items():
            h = b["elasticities"][key][name]
            assert abs(g - h) <= rtol * max(abs(h), 1e-300) + 1e-12, (key, name, g, h)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--baseline", default="b69d0c2")
    parser.add_argument("--baseline-dir", default=None)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--record", action="store_true")
    args = parser.parse_args()
    out = output_dir()
    base_dir = pathlib.Path(args.baseline_dir or f"/tmp/jp_base_{args.baseline}")
    ensure_baseline(base_dir, args.baseline)
    runs = {"baseline": [], "new": []}
    for _ in range(args.rounds):
        for name, tree in (("baseline", base_dir), ("new", ROOT)):
            runs[name].append(run(tree, args.repeats))
            print(name, runs[name][-1]["seconds"], "load", runs[name][-1]["load"], flush=True)
    _agree(runs["new"][0], runs["baseline"][0])
    best = {name: {k: min(r["seconds"][k] for r in rs) for k in rs[0]["seconds"]}
            for name, rs in runs.items()}
    (out / "critical_core.json").write_text(json.dumps(
        {"baseline": args.baseline, "runs": runs, "best": best}, indent=2))
    lines = [
        "# One critical-point solve and its elasticities, warm, against a baseline",
        "",
        f"Seed plate in water, `Ns, N1 = 4, 16`; baseline {args.baseline}, new = this "
        f"checkout; minimum of {args.repeats} calls per process, {args.rounds} "
        "alternating processes per variant. Speeds and elasticities of both agree to "
        "1e-9 (checked).",
        "",
        "| call | baseline ms | new ms | baseline / new |",
        "|---|---:|---:|---:|",
    ]
    for k in best["new"]:
        b, n = best["baseline"][k] * 1e3, best["new"][k] * 1e3
        lines.append(f"| `{k}` | {b:.2f} | {n:.2f} | {b / n:.1f} |")
    loads = [r["load"] for rs in runs.values() for r in rs]
    lines += ["", f"1-minute load average during the runs: {min(loads):.1f} to "
              f"{max(loads):.1f} (2 cores)."]
    (out / "critical_core.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
