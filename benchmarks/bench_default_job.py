"""Wall and CPU time of the default job, `jaxplate run`, cold and warm, against a baseline.

Each measurement is a fresh process running `jaxplate run --out DIR` (the seed
plate in water: every figure, results.json and the printed summary), with JAX's
persistent compilation cache on (`jaxplate._app.cache`, as `jaxplate` does):

- cold: an empty persistent-cache directory (`XDG_CACHE_HOME` a new folder);
- warm: the same directory again, filled by the cold run.

Variants, interleaved in each repeat (minimum over repeats reported):

- `baseline`: the code at `--baseline` (a `git worktree` at `--baseline-dir`, on
  `PYTHONPATH`), run by `--baseline-python` (a virtual environment holding what
  the baseline's own pyproject.toml installs: the packages differ between
  commits, ml_dtypes for one);
- `new`: this checkout, or `--new-dir` (a worktree of a commit keeps other
  people's uncommitted edits out);
- `new, NAME=VALUE` (information only, with `--extra NAME=VALUE`, repeatable):
  the new code with that environment variable set, e.g.
  `JAXPLATE_FULL_OPTIMIZATION=1` (XLA's full optimisation, as before
  `cache.light_compilation`).

Each process is `python -m jaxplate run`, so the command line's own start-up
order is what is timed.

The numbers of every run's printed summary (less the `wrote:` line and the Newton step
counts, which are recorded), in order, must equal the baseline's before a time is
reported (the wording may differ); CPU time is user + system of the process
(`os.wait4`), less sensitive than wall time to other work on a shared machine,
and the 1-minute load average is recorded with each run. Writes
`default_job.json` and `default_job.md` to a scratch folder, or
`benchmarks/results/` with `--record`.

Run: `python benchmarks/bench_default_job.py [--repeats 2] [--baseline COMMIT]
[--baseline-python VENV/bin/python] [--new-dir WORKTREE] [--record]` (about 5
minutes on 2 cores with 4 repeats).
"""

import argparse
import json
import os
import pathlib
import platform
import re
import subprocess
import sys
import tempfile
import time

from _output import output_dir

ROOT = pathlib.Path(__file__).resolve().parent.parent

# `python -m jaxplate ARGS` from the variant's tree (checked): the command line's own
# start-up order (the new one starts its figure process before importing JAX).
DRIVER = (
    "import runpy, sys, jaxplate; assert jaxplate.__file__.startswith(sys.argv[1]), "
    "(jaxplate.__file__, sys.argv[1]); sys.argv = ['jaxplate'] + sys.argv[2:]; "
    "runpy.run_module('jaxplate', run_name='__main__', alter_sys=True)"
)


def ensure_baseline(path: pathlib.Path, commit: str) -> None:
    if not (path / "jaxplate" / "__init__.py").exists():
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", str(path), commit],
                       check=True, capture_output=True)


#: Environment variables each variant starts without (the variants set their own).
CLEARED = ("JAXPLATE_NO_CACHE", "JAXPLATE_FULL_OPTIMIZATION", "EQX_ON_ERROR")


#: A critical point's Newton step count: how the solve went, not a result. The map
#: hands Newton transitions refined further than b69d0c2's did, so the new code
#: prints fewer steps; the counts are recorded beside the times, not compared.
NEWTON_STEPS = re.compile(r"(\d+) Newton steps?")


def _numbers(summary: str) -> list[str]:
    """The numbers of a printed summary, in order, as printed, less Newton step counts."""
    return re.findall(r"[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?", NEWTON_STEPS.sub("", summary))


def run_job(variant: str, cache: pathlib.Path, baseline: pathlib.Path,
            new: pathlib.Path, python: dict, extra_env: dict) -> tuple[float, float, str]:
    """`(wall s, CPU s, printed summary)` of one fresh `jaxplate run` process (CPU:
    user + system of the process and its figure process, less sensitive than wall
    time to other work on a shared machine). The driver checks that `jaxplate` is
    imported from the variant's checkout; `python[variant]` runs it (each commit
    with the packages its own pyproject.toml installs)."""
    env = dict(os.environ, XDG_CACHE_HOME=str(cache))
    for name in CLEARED:
        env.pop(name, None)
    env.update(extra_env[variant])
    out_dir = tempfile.mkdtemp(prefix="jaxplate-job-")
    tree = baseline if variant == "baseline" else new
    env["PYTHONPATH"] = str(tree)
    cmd = [python[variant], "-c", DRIVER, str(tree), "run", "--out", out_dir]
    t0 = time.perf_counter()
    with open(os.path.join(out_dir, "stdout"), "w+") as so, \
            open(os.path.join(out_dir, "stderr"), "w+") as se:
        proc = subprocess.Popen(cmd, env=env, stdout=so, stderr=se, cwd=out_dir)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        so.seek(0)
        se.seek(0)
        stdout, stderr = so.read(), se.read()
    if proc.returncode != 0:
        raise RuntimeError(f"{variant}: exit {proc.returncode}\n{stderr[-3000:]}")
    summary = "\n".join(line for line in stdout.splitlines() if not line.startswith("wrote:"))
    return wall, usage.ru_utime + usage.ru_stime, summary


def _version(python: str, package: str) -> str:
    return subprocess.run([python, "-c", f"import importlib.metadata as m; "
                           f"print(m.version({package!r}))"], capture_output=True,
                          text=True).stdout.strip()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--baseline", default="b69d0c2",
                        help="commit to time as 'baseline' (default: the last one with "
                        "jaxplate's store of compiled programs)")
    parser.add_argument("--baseline-dir", default=None,
                        help="where its worktree goes (default /tmp/jp_base_<commit>)")
    parser.add_argument("--new-dir", default=str(ROOT),
                        help="checkout to time as 'new' (default this one; a worktree of "
                        "a commit keeps others' uncommitted edits out)")
    parser.add_argument("--baseline-python", default=sys.executable,
                        help="interpreter for the baseline (a virtual environment with "
                        "what the baseline's pyproject.toml installs; default this one)")
    parser.add_argument("--extra", action="append", default=[], metavar="NAME=VALUE",
                        help="also time the new code with this environment variable set "
                        "(information only; repeatable)")
    parser.add_argument("--record", action="store_true")
    args = parser.parse_args()
    out = output_dir()
    baseline = pathlib.Path(args.baseline_dir or f"/tmp/jp_base_{args.baseline}")
    ensure_baseline(baseline, args.baseline)
    extra_env = {"baseline": {}, "new": {}}
    for item in args.extra:
        name, _, value = item.partition("=")
        extra_env[f"new, {name}={value}"] = {name: value}
    variants = list(extra_env)
    python = {v: sys.executable for v in variants}
    python["baseline"] = args.baseline_python
    times = {v: {"cold": [], "warm": []} for v in variants}
    cpu = {v: {"cold": [], "warm": []} for v in variants}
    loads = []
    reference = None
    newton_steps = {}
    for r in range(args.repeats):
        for v in variants:
            cache = pathlib.Path(tempfile.mkdtemp(prefix="jaxplate-cache-"))
            for phase in ("cold", "warm"):
                wall, cpu_s, summary = run_job(v, cache, baseline, pathlib.Path(args.new_dir),
                                               python, extra_env)
                if reference is None:
                    reference = summary
                newton_steps.setdefault(v, NEWTON_STEPS.findall(summary))
                if _numbers(summary) != _numbers(reference):
                    raise AssertionError(f"{v} ({phase}) printed a different summary:\n"
                                         f"{summary}\n--- baseline:\n{reference}")
                times[v][phase].append(wall)
                cpu[v][phase].append(cpu_s)
                loads.append(os.getloadavg()[0])
                print(f"repeat {r}: {v:24s} {phase}: {wall:6.2f} s wall, {cpu_s:6.2f} s CPU "
                      f"(load {loads[-1]:.1f})", flush=True)
    best = {v: {p: min(ts) for p, ts in d.items()} for v, d in times.items()}
    best_cpu = {v: {p: min(ts) for p, ts in d.items()} for v, d in cpu.items()}
    info = {
        "machine": f"{platform.platform()}, {os.cpu_count()} CPUs",
        "baseline": args.baseline,
        "python": python,
        "ml_dtypes": {v: _version(python[v], "ml_dtypes") for v in ("baseline", "new")},
        "new": args.new_dir,
        "repeats": args.repeats,
        "seconds_min": best,
        "seconds_all": times,
        "cpu_seconds_min": best_cpu,
        "cpu_seconds_all": cpu,
        "load_average_1min": loads,
        "summary_numbers_identical": True,
        "newton_steps": newton_steps,
        "summary": reference,
    }
    (out / "default_job.json").write_text(json.dumps(info, indent=2))
    lines = [
        "# Default job (`jaxplate run`), fresh process, wall and CPU time",
        "",
        f"{info['machine']}; minimum of {args.repeats} interleaved repeats; "
        f"`benchmarks/bench_default_job.py`. Cold: empty cache directory; warm: the "
        f"same directory again (JAX's persistent compilation cache on in every "
        f"variant). Baseline: {args.baseline}, with ml_dtypes "
        f"{info['ml_dtypes']['baseline']} (new: {info['ml_dtypes']['new']}). Every run "
        "printed the baseline's "
        "numbers, in order (checked), less the critical points' Newton step counts: "
        + "; ".join(f"{v} {', '.join(n)}" for v, n in newton_steps.items())
        + ". 1-minute load average during the runs: "
        f"{min(loads):.1f} to {max(loads):.1f}.",
        "",
        "| variant | cold wall s | warm wall s | cold CPU s | warm CPU s |",
        "|---|---|---|---|---|",
    ]
    for v in variants:
        lines.append(f"| {v} | {best[v]['cold']:.1f} | {best[v]['warm']:.1f} "
                     f"| {best_cpu[v]['cold']:.1f} | {best_cpu[v]['warm']:.1f} |")
    lines += [
        "",
        "Rows `new, NAME=VALUE` run the new code with that environment variable set "
        "(information only).",
        "",
        "All runs (s): " + "; ".join(
            f"{v} {phase} " + ", ".join(f"{t:.2f}" for t in times[v][phase])
            for v in ("new", "baseline") for phase in ("cold", "warm")) + ".",
    ]
    (out / "default_job.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
