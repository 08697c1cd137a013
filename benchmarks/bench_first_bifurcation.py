"""The first bifurcation diagram in a fresh process: compile time of the nonlinear
analyses, this tree against a baseline checkout, in the same run.

Panel: the README's supersonic square panel (aluminium 0.5 x 0.5 x 0.001 m, piston
theory at M = 2, mass ratio 0.1), 2 x 2 modes.

- `command`: `jaxplate bifurcation --fluid piston ... --modes 2 --lambda-max 900
  --quiet` with an empty cache (`JAXPLATE_NO_CACHE=1`), wall time of the process;
  its printed lines must be the baseline's, every one.
- `branch`: in a fresh process, after the model, its Hopf point and the cycle at
  1.003 lambda_cr, `continue_periodic_orbits` from there to 1.5 lambda_cr (the
  diagram's continuation): the first call (cold: tracing and compiling the
  continuation program) and the least of 3 more (warm), with the branch it gives.
- `branch_6x1`: the same at (6, 1) modes (the panel as a user asks for panel
  flutter, 12 states), one warm call after the cold one, at most 60 points.

The two trees run at the same time, each pinned to one core (`taskset`, one BLAS
thread), swapping cores from round to round (`--rounds`, default 3); each time is
the least over the rounds. On this VM, whose speed drifts by up to 2x for minutes,
sequential runs of the two trees compared no better than noise.

Run: python benchmarks/bench_first_bifurcation.py --base /tmp/jp_base [--rounds 3]
[--record]
"""

import json
import os
import subprocess
import sys
import tempfile
import threading
import time

# The worker's modes for each branch measure.
METHODS = {"branch": "2", "branch_6x1": "6,1"}
COMMAND = ["bifurcation", "--fluid", "piston", "--a", "0.5", "--b", "0.5", "--h", "1e-3",
           "--E", "7e10", "--rho", "2700", "--air-density", "0.54", "--modes", "2",
           "--lambda-max", "900", "--quiet"]


def branch_worker(modes):
    t0 = time.perf_counter()
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    import jaxplate as jp
    from jaxplate._analyses.bifurcation import _CycleField
    from jaxplate._analyses.cycle_continuation import continue_periodic_orbits
    from jaxplate._analyses.periodic import dominant_mode
    from jaxplate._solution import result_name

    plate = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
    air = jp.PistonTheory(mach=2.0, rho=0.54)
    rom = jp.build(jp.Design(plate=plate, fluid=air), modes, nonlinear=True)
    cps = jp.critical_points(rom.linear, float(air.speed_for_lambda(plate, 900.0)), num=41)
    vh = float([p for _, p in cps if p is not None and p.kind == "hopf"][0].speed)
    first = jp.limit_cycle(rom, vh * np.sqrt(1.003))
    n = rom.size

    def run():
        return continue_periodic_orbits(
            _CycleField(rom, vh), first.orbit, 1.003, ds=0.02, p_min=1.0, p_max=1.5,
            section=n + dominant_mode(first.orbit.states, n), max_points=60)[1]

    t = time.perf_counter()
    branch = run()
    cold = time.perf_counter() - t
    warm = []
    for _ in range(3 if modes == 2 else 1):
        t = time.perf_counter()
        branch = run()
        warm.append(time.perf_counter() - t)
    print("RESULT " + json.dumps({
        "cold_s": cold, "warm_s": min(warm), "process_s": time.perf_counter() - t0,
        "points": int(branch.parameter.size), "p_end": float(branch.parameter[-1]),
        "period_end": float(branch.states[-1, -1]), "result": result_name(branch.result)}))


def launch(tree, method, core):
    """A fresh process of `method` on `tree`, pinned to `core`."""
    env = dict(os.environ, PYTHONPATH=tree, OPENBLAS_NUM_THREADS="1", JAXPLATE_NO_CACHE="1")
    scratch = tempfile.mkdtemp(prefix="jaxplate-bench-")  # `-m` puts the cwd first
    args = ([sys.executable, "-m", "jaxplate", *COMMAND] if method == "command"
            else [sys.executable, os.path.abspath(__file__), "--worker", METHODS[method]])
    return subprocess.Popen(["taskset", "-c", str(core), *args], cwd=scratch, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def collect(procs, method):
    """Each process's output, and for the command its own wall time (from launch to
    its exit, waited for by a thread each: the two finish at different times)."""
    started, done = time.perf_counter(), {}

    def wait(tree, proc):
        out, err = proc.communicate(timeout=1800)
        done[tree] = out, err, time.perf_counter() - started

    threads = [threading.Thread(target=wait, args=item) for item in procs.items()]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    results = {}
    for tree, proc in procs.items():
        out, err, wall = done[tree]
        if proc.returncode != 0:
            raise RuntimeError(f"{method} failed: {err[-2000:]}")
        lines = out.splitlines()
        results[tree] = ({"wall_s": wall, "lines": [x for x in lines if x.strip()]}
                         if method == "command" else
                         json.loads([x for x in lines if x.startswith("RESULT ")][-1][7:]))
    return results


def main():
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _output import output_dir

    out_dir = output_dir()
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    base = sys.argv[sys.argv.index("--base") + 1]
    commit = subprocess.run(["git", "-C", base, "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    this = subprocess.run(["git", "-C", here, "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True).stdout.strip()
    rounds = int(sys.argv[sys.argv.index("--rounds") + 1]) if "--rounds" in sys.argv else 3
    loads = [os.getloadavg()[0]]
    runs = {tree: {"command": [], **{m: [] for m in METHODS}} for tree in ("this", "base")}
    for k in range(rounds):
        for method in ("command", *METHODS):
            cores = {"this": k % 2, "base": 1 - k % 2}
            procs = {tree: launch(path, method, cores[tree])
                     for tree, path in (("this", here), ("base", base))}
            for tree, result in collect(procs, method).items():
                runs[tree][method].append(result)
            loads.append(os.getloadavg()[0])
            took = {tree: runs[tree][method][-1] for tree in runs}
            print(f"round {k + 1} {method}: " + ", ".join(
                f"{tree} {r.get('wall_s', r.get('cold_s')):.2f} s" for tree, r in took.items()),
                flush=True)
    same = all(r["lines"] == runs["base"]["command"][0]["lines"]
               for tree in runs for r in runs[tree]["command"])

    def least(tree, method, key):
        return min(r[key] for r in runs[tree][method])

    report = {"this": this, "baseline": commit, "rounds": rounds, "load_1min": loads,
              "same_output": same, "runs": runs}
    (out_dir / "first_bifurcation.json").write_text(json.dumps(report, indent=2))
    b_this, b_base = runs["this"]["branch"][0], runs["base"]["branch"][0]
    rows = [("`jaxplate bifurcation`, empty cache (process wall s)", "command", "wall_s"),
            ("first continuation (s)", "branch", "cold_s"),
            ("continuation, warm (s)", "branch", "warm_s"),
            ("(6, 1) modes: first continuation (s)", "branch_6x1", "cold_s"),
            ("(6, 1) modes: continuation, warm (s)", "branch_6x1", "warm_s")]
    lines = [
        "# The first bifurcation diagram in a fresh process",
        "",
        f"`benchmarks/bench_first_bifurcation.py` (docstring for the method): this tree "
        f"({this}) against {commit}, run at the same time, each pinned to one core, "
        f"{rounds} rounds, least of each. README panel, piston theory, 2 x 2 modes. "
        f"1-minute load average {min(loads):.1f} to {max(loads):.1f}.",
        "",
        f"| measure | this | {commit} | {commit} / this |",
        "|---|---:|---:|---:|",
    ]
    for name, method, key in rows:
        a, b = least("this", method, key), least("base", method, key)
        lines.append(f"| {name} | {a:.3f} | {b:.3f} | {b / a:.2f} |")
    lines += [
        "",
        f"The command printed the same lines in every run of both trees: {same}.",
        f"Branch to lambda / lambda_cr = 1.5: {b_this['points']} points, period at its "
        f"end {b_this['period_end']:.12g} ({b_base['points']} points and "
        f"{b_base['period_end']:.12g} at {commit}; the step control sampled the same "
        "curve at other points where the two differ in number).",
    ]
    for tree in ("this", "base"):
        b = runs[tree]["branch_6x1"][0]
        lines.append(f"At (6, 1) modes, {this if tree == 'this' else commit}: {b['points']} "
                     f"points to lambda / lambda_cr = {b['p_end']:.6g}, period at its end "
                     f"{b['period_end']:.12g} ({b['result']}).")
    (out_dir / "first_bifurcation.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    if "--worker" in sys.argv:
        modes = tuple(int(x) for x in sys.argv[sys.argv.index("--worker") + 1].split(","))
        branch_worker(modes[0] if len(modes) == 1 else modes)
    else:
        main()
