"""Limit cycles against brute force: `limit_cycle` against direct integration until
the amplitude settles, at equal accuracy, warm and cold, and the continuation step.

Panel: the README's supersonic square panel (aluminium 0.5 x 0.5 x 0.001 m,
piston theory at M = 2, mass ratio 0.1), undamped, at 1.02 times its Hopf speed,
with 2 x 2 modes (the README's), (6, 1) and (12, 1) modes.

- Brute force (the baseline): `jaxplate.simulate` from a small perturbation along
  the most unstable linear mode in chunks of 20 linear periods until the peak
  amplitude changes by less than 1e-4 from one chunk to the next, then the largest
  deflection of the last period.
- `limit_cycle(rom, speed)` with its defaults (integrator 1e-10, Newton 1e-9), and
  at the accuracy of the baseline (integrator `rtol=1e-8`, Newton `newton_rtol=1e-5`).
- The continuation step: `limit_cycle(rom, 1.01 speed, guess=cycle)` from the cycle
  at `speed`, at (6, 1), (12, 1), (12, 3) (Newton from the tangent prediction from 48
  states on), and a branch of such steps at (12, 2) from 1.02 to 1.98 Hopf speeds,
  through its changes of stability, against the baseline's.

Errors are of the largest deflection, against `limit_cycle` with its defaults.
Each method runs in a fresh process: its first call is the cold time (after the
model and its Hopf point are built), the warm time is the least of 3 repeats. The
whole set of processes runs `--rounds` times (default 2), alternating, and each time
is the least over the rounds: this VM's speed drifts by up to 2x for minutes at a
time, which one process does not see through.
`limit_cycle` of a baseline checkout (`--base PATH`, named by its commit) runs in the
same way, in the same run.

Run: python benchmarks/bench_limit_cycle.py [--record] [--base /tmp/jp_base_c342ea2]
[--rounds 2]
"""

import json
import os
import subprocess
import sys
import time

import numpy as np

CASES = {"2x2": 2, "(6,1)": (6, 1), "(12,1)": (12, 1), "(12,2)": (12, 2), "(12,3)": (12, 3)}
# The branch: natural continuation steps from 1.02 Hopf speeds (the speed above).
BRANCH = np.arange(1.06, 2.001, 0.04) / 1.02
MATCHED = dict(rtol=1e-8, atol=1e-10, newton_rtol=1e-5, newton_atol=1e-7)
REPEATS = 3


def worker(case, method):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxplate as jp
    from jaxplate._solution import result_name

    try:
        from jaxplate._physics.basis import max_deflection
    except ImportError:  # the baseline checkout
        from jaxplate._analyses.equilibria import max_deflection
    plate = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
    air = jp.PistonTheory(mach=2.0, rho=0.54)
    rom = jp.build(jp.Design(plate=plate, fluid=air), CASES[case], nonlinear=True)
    cps = jp.critical_points(rom.linear, float(air.speed_for_lambda(plate, 900.0)), num=41)
    speed = 1.02 * float([p for _, p in cps if p is not None and p.kind == "hopf"][0].speed)
    n = rom.size

    def brute():
        lam, vec = (np.asarray(x) for x in rom.eigenpairs(speed))
        k = int(np.argmax(lam.real))
        v = np.real(vec[:, k] / vec[np.argmax(np.abs(vec[:n, k])), k])
        theta, theta_dot = (np.asarray(x) for x in rom.to_si(0.01 * v / np.max(np.abs(v[:n]))))
        duration = 20 * 2 * np.pi / abs(lam[k].imag)
        prev, periods = None, 0
        while True:
            sim = jp.simulate(rom, speed, theta, theta_dot, duration, num_saves=801)
            z = np.asarray(sim.z)
            periods += 20
            peak = float(np.max(np.abs(z[-80:, :n])))
            theta, theta_dot = np.asarray(sim.theta[-1]), np.asarray(sim.theta_dot[-1])
            if prev is not None and abs(peak - prev) <= 1e-4 * peak:
                break
            prev = peak
        amp = float(max_deflection(np.asarray(sim.theta)[-41:], rom.linear.modes).max())
        return amp, periods

    def cycle(**kw):
        c = jp.limit_cycle(rom, speed, **kw)
        assert bool(c.stable), "the cycle must be stable"
        return float(c.max_deflection), c.settling_time / float(c.period)

    if method == "step":
        c0 = jp.limit_cycle(rom, speed)

        def run():
            c = jp.limit_cycle(rom, 1.01 * speed, guess=c0)
            return float(c.max_deflection), int(c.orbit.num_steps)
    elif method == "branch":
        c0 = jp.limit_cycle(rom, speed)

        def run():
            c, found = c0, []
            for f in BRANCH:
                c = jp.limit_cycle(rom, f * speed, guess=c)
                found.append([float(c.max_deflection), bool(c.stable), int(c.orbit.num_steps),
                              result_name(c.result) == "successful", float(c.period)])
            return found[-1][0], found
    else:
        run = {"brute": brute, "lc": cycle, "lc_1e4": lambda: cycle(**MATCHED)}[method]
    t = time.perf_counter()
    out = run()
    cold = time.perf_counter() - t
    warm = []
    for _ in range(1 if method == "branch" else REPEATS):
        t = time.perf_counter()
        out = run()
        warm.append(time.perf_counter() - t)
    print("RESULT " + json.dumps({"case": case, "method": method, "cold_s": cold,
                                  "warm_s": min(warm), "amplitude_m": out[0],
                                  "extra": out[1]}))


def launch(path, case, method):
    env = dict(os.environ, PYTHONPATH=path, OPENBLAS_NUM_THREADS="1", JAXPLATE_NO_CACHE="1")
    proc = subprocess.run([sys.executable, __file__, "--worker", case, method], env=env,
                          capture_output=True, text=True, timeout=1800)
    lines = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
    if not lines:
        print(proc.stdout[-2000:], proc.stderr[-2000:])
        return {"case": case, "method": method, "error": proc.stderr.splitlines()[-1:]}
    row = json.loads(lines[-1][7:])
    print(f"  {path.split('/')[-1]:>16s} {case:>7s} {method:>7s}  cold {row['cold_s']:7.2f} s"
          f"  warm {row['warm_s']:8.4f} s  amplitude {row['amplitude_m']:.9e}")
    return row


def least(found):
    """One row per `(case, method)`: the least warm and cold times over its runs (the
    other fields of the run with the least warm time)."""
    out = {}
    for r in found:
        if "error" in r:
            continue
        key = (r["case"], r["method"])
        best = out.setdefault(key, dict(r))
        if r["warm_s"] < best["warm_s"]:
            out[key] = dict(r, cold_s=min(r["cold_s"], best["cold_s"]))
        else:
            best["cold_s"] = min(r["cold_s"], best["cold_s"])
    return list(out.values())


def main():
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _output import output_dir

    out = output_dir()
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    base = sys.argv[sys.argv.index("--base") + 1] if "--base" in sys.argv else None
    commit = base and subprocess.run(["git", "-C", base, "rev-parse", "--short", "HEAD"],
                                     capture_output=True, text=True).stdout.strip()
    rounds = int(sys.argv[sys.argv.index("--rounds") + 1]) if "--rounds" in sys.argv else 2
    load = os.getloadavg()
    runs = {"new": [], "base": []}
    for _ in range(rounds):
        for case in ("2x2", "(6,1)", "(12,1)"):
            for method in ("brute", "lc", "lc_1e4"):
                runs["new"].append(launch(here, case, method))
            if base:
                runs["base"].append(launch(base, case, "lc"))
        for case in ("(6,1)", "(12,1)", "(12,3)"):
            runs["new"].append(launch(here, case, "step"))
            if base:
                runs["base"].append(launch(base, case, "step"))
        runs["new"].append(launch(here, "(12,2)", "branch"))
        if base:
            runs["base"].append(launch(base, "(12,2)", "branch"))
    load = [round(a, 2) for a in load] + [round(a, 2) for a in os.getloadavg()]
    rows = {code: least(found) for code, found in runs.items()}

    def find(code, case, method):
        return next((r for r in rows[code] if r["case"] == case and r["method"] == method
                     and "error" not in r), None)

    lines = ["# Limit cycles against brute force", "",
             f"Load average (1, 5, 15 min) at the start and the end: {load[:3]}, {load[3:]};"
             " one BLAS thread; CPU.", "",
             f"Warm: least of 3 repeats in each of {rounds} alternating rounds of fresh "
             "processes; cold: the least first call in a fresh process (after the "
             "model and its Hopf point). Error: largest deflection against `limit_cycle` "
             "with its defaults. Speed-up: brute force time over `limit_cycle` time.", "",
             "| modes | method | warm s | cold s | error | periods integrated | speed-up warm "
             "| speed-up cold |", "|---|---|---|---|---|---|---|---|"]
    for case in ("2x2", "(6,1)", "(12,1)"):
        ref, bf = find("new", case, "lc"), find("new", case, "brute")
        for code, method, name in (("new", "brute", "brute force (baseline)"),
                                   ("new", "lc", "limit_cycle"),
                                   ("new", "lc_1e4", "limit_cycle, accuracy 1e-4"),
                                   ("base", "lc", f"limit_cycle at {commit}")):
            r = find(code, case, method)
            if r is None or ref is None or bf is None:
                continue
            err = r["amplitude_m"] / ref["amplitude_m"] - 1
            lines.append(f"| {case} | {name} | {r['warm_s']:.4f} | {r['cold_s']:.2f} | "
                         f"{err:.1e} | {r['extra']:.0f} | {bf['warm_s'] / r['warm_s']:.2f} | "
                         f"{bf['cold_s'] / r['cold_s']:.2f} |")
    lines += ["", "Continuation step `limit_cycle(rom, 1.01 speed, guess=cycle)` (cold: the "
              "first step in the process, after the cycle at `speed`; amplitude: the "
              "step's largest deflection against the baseline's):", "",
              f"| modes | warm s | {commit} warm s | cold s | {commit} cold s | Newton steps "
              f"| {commit} Newton steps | amplitude against {commit} |",
              "|---|---|---|---|---|---|---|---|"]
    for case in ("(6,1)", "(12,1)", "(12,3)"):
        r, b = find("new", case, "step"), find("base", case, "step")
        if r is not None:
            cells = ["", "", "", ""] if b is None else [
                format(b["warm_s"], ".3f"), format(b["cold_s"], ".2f"), str(b["extra"]),
                format(r["amplitude_m"] / b["amplitude_m"] - 1, ".1e")]
            lines.append(f"| {case} | {r['warm_s']:.3f} | {cells[0]} | {r['cold_s']:.2f} | "
                         f"{cells[1]} | {r['extra']} | {cells[2]} | {cells[3]} |")
    r, b = find("new", "(12,2)", "branch"), find("base", "(12,2)", "branch")
    if r is not None:
        lines += ["", f"A branch at (12,2) modes (48 states): {len(BRANCH)} steps "
                  "`limit_cycle(rom, f speed, guess=previous)` from 1.02 to 1.98 Hopf speeds "
                  "(steps of 0.04), warm (the second run in the process):", "",
                  "| tree | warm s | Newton steps | unstable cycles | failed steps |",
                  "|---|---|---|---|---|"]
        for name, row in (("this tree", r), (commit, b)):
            if row is not None:
                steps = row["extra"]
                lines.append(f"| {name} | {row['warm_s']:.2f} | {sum(x[2] for x in steps)} | "
                             f"{sum(not x[1] for x in steps)} | {sum(not x[3] for x in steps)} |")
        if b is not None:
            pairs = list(zip(r["extra"], b["extra"]))
            period = max(abs(x[4] / y[4] - 1) for x, y in pairs)
            amplitude = max(abs(x[0] / y[0] - 1) for x, y in pairs)
            same = all(x[1] == y[1] for x, y in pairs)
            lines += ["", f"Largest relative difference along the branch against {commit}: "
                      f"periods {period:.1e}, largest deflections {amplitude:.1e} (sampled at "
                      "257 states over the period from the orbit's start, one of the two "
                      "turning points of the section: to about 7.5e-5); the same stability "
                      f"at every step: {same}."]
    text = "\n".join(lines) + "\n"
    print(text)
    (out / "limit_cycle.md").write_text(text)
    (out / "limit_cycle.json").write_text(json.dumps({"load": load, "rows": rows, "runs": runs},
                                                     indent=1))


if __name__ == "__main__":
    if "--worker" in sys.argv:
        i = sys.argv.index("--worker")
        worker(sys.argv[i + 1], sys.argv[i + 2])
    else:
        main()
