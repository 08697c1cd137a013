"""Stress run (issue 8): the long cases of the stress suite, with a summary table.

    python benchmarks/stress/run_stress.py        # writes benchmarks/stress/results.md

Cases (each records what it checks and the figure it measured):

- Newton verdicts: the 21-start experiment on the seed plate (`jp.Plate()`,
  `PotentialFlow(circulation_modes=16)`, 4 x 4 modes): coupled-mode-flutter
  Newton from 21 speeds over 100-3000 m/s, with the right frequency (that of the
  first onset) and a wrong one (half of it), without (`verify=False`, the defining
  system alone) and with the host check. A point reported converged is wrong when
  its speed is none of the flutter onsets / ends of the exact stability map to
  1e-6. The same for the Hopf system of damped piston theory, and the divergence
  system from 1 m/s.
- Load: plate modes `Ns` 4 to 10 (with `N1 = 2 Ns`), kernels `N1` 32 and 40,
  thin and thick plates, aspect ratios 1/30 and 30, air to water, 100x the flutter
  speed, a long integration (energy conservation over 2000 periods).
- Faults: inputs that make the computation fail; each must end in a failure
  outcome, not a crash or a plausible number.
- Bad inputs: each must raise a `ValueError` naming the argument.
"""

import inspect
import json
import math
import os
import subprocess
import sys
import time
import warnings

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jaxplate as jp  # noqa: E402
from jaxplate._analyses.critical import solve_critical_point  # noqa: E402
from jaxplate._physics.kernels import default_order  # noqa: E402
from jaxplate._solution import result_name  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
SEED = jp.Plate()
ALU = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)

rows = []  # (group, case, check, figure, ok)


def record(group, case, check, figure, ok):
    rows.append((group, case, check, figure, bool(ok)))
    print(f"[{'ok' if ok else 'FAIL'}] {group}: {case}: {figure}", flush=True)


# ------------------------------------------------------------- Newton verdicts


def _solve(model, kind, v, w, verify):
    # A baseline checkout may predate `verify` (then Newton's verdict is all there is).
    if "verify" in inspect.signature(solve_critical_point).parameters:
        return solve_critical_point(model, kind, v, w, verify=verify)
    return solve_critical_point(model, kind, v, w)


def _seed4():
    return jp.linear_model(SEED, jp.PotentialFlow(circulation_modes=16), 4)


def newton_counts(verify: bool) -> list:
    """`[system, start frequency, converged, wrong]` rows of the far-start experiment."""
    out = []
    model = _seed4()
    smap = jp.stability_map(model, 3000.0, num=201)
    exact = np.array([t.speed for t in smap.transitions
                      if t.kind in ("coupled_mode_flutter", "flutter_end")])
    wf = next(t.frequency for t in smap.transitions if t.kind == "coupled_mode_flutter")
    for label, w in (("right", wf), ("wrong (half)", 0.5 * wf)):
        conv = wrong = 0
        for v in np.linspace(100.0, 3000.0, 21):
            p = _solve(model, "coupled_mode_flutter", v, w, verify)
            if bool(p.converged):
                conv += 1
                wrong += not np.min(np.abs(exact / float(p.speed) - 1)) < 1e-6
        out.append(["seed coupled-mode flutter, 21 starts", label, conv, wrong])
    piston = jp.linear_model(ALU, jp.PistonTheory(mach=2.0), 3, damping_ratios=0.005)
    hmap = jp.stability_map(piston, None, num=101)
    onsets = np.array([t.speed for t in hmap.transitions if t.kind in ("hopf", "hopf_end")])
    first = next(t for t in hmap.transitions if t.kind == "hopf")
    conv = wrong = 0
    for fac in (0.3, 1.0, 3.0):
        for v in np.linspace(0.1, 5.0, 11) * first.speed:
            p = _solve(piston, "hopf", v, fac * first.frequency, verify)
            if bool(p.converged):
                conv += 1
                s = float(p.speed)
                inside = s < hmap.intervals[-1].v_to
                wrong += not (inside and np.min(np.abs(onsets / s - 1)) < 1e-5)
    out.append(["damped piston Hopf, 33 starts", "0.3x, 1x, 3x the first onset's", conv, wrong])
    return out


def newton_experiment(baseline: str | None):
    """The far-start table: a baseline checkout (subprocess), the defining system
    alone (`verify=False`) and with the host check."""
    columns = {}
    if baseline:
        env = dict(os.environ, PYTHONPATH=os.path.abspath(baseline))
        run = subprocess.run([sys.executable, os.path.abspath(__file__), "--counts"],
                             capture_output=True, text=True, env=env, check=True)
        columns["baseline"] = json.loads(run.stdout.strip().splitlines()[-1])
    columns["alone"] = newton_counts(False)
    columns["checked"] = newton_counts(True)
    for row in columns["checked"]:
        record("newton", f"{row[0]}, {row[1]} frequency, checked",
               "converged points that are not onsets/ends of the exact map",
               f"{row[2]} converged, {row[3]} wrong", row[3] == 0)
    model = _seed4()
    p = solve_critical_point(model, "divergence", 1.0)
    vd = np.asarray(model.divergence_speeds())
    ok = bool(p.converged) and int(p.index) == 2 and abs(float(p.speed) / vd[2] - 1) < 1e-12
    record("newton", "divergence from 1 m/s", "index of the divergence found",
           f"index {int(p.index)} ({float(p.speed):.2f} m/s; exact third {vd[2]:.2f})", ok)
    return columns


# ----------------------------------------------------------------------- load


def load_cases():
    vds = []
    for ns in (4, 6, 8, 10):
        t0 = time.perf_counter()
        model = jp.linear_model(SEED, jp.PotentialFlow(circulation_modes=2 * ns), ns)
        vd = float(model.divergence_speeds()[0])
        vds.append(vd)
        dt = time.perf_counter() - t0
        ok = math.isfinite(vd) and vd > 0
        if len(vds) >= 3:  # converging: successive changes shrink
            ok = ok and abs(vds[-1] - vds[-2]) <= abs(vds[-2] - vds[-3])
        record("load", f"Ns = {ns}, N1 = {2 * ns}", "first divergence speed converges in Ns",
               f"{vd:.3f} m/s ({dt:.1f} s)", ok)
    for n1 in (32, 40):
        t0 = time.perf_counter()
        A = np.asarray(jp.hypersingular_matrix(1.0, 1.0, n1))
        dt = time.perf_counter() - t0
        ref = np.asarray(jp.hypersingular_matrix(1.0, 1.0, n1,
                                                 order=default_order(n1, n1) + 8))
        err = np.abs(A - ref).max() / np.abs(A).max()
        top = np.linalg.eigvalsh(A).max()
        record("load", f"kernel N1 = {n1} ({n1 * n1} modes)",
               "negative definite; default order at round-off (vs +8 points)",
               f"max eig {top:.2e}, err {err:.1e} ({dt:.1f} s)", top < 0 and err < 1e-11)
    base = float(jp.linear_model(SEED, jp.PotentialFlow(circulation_modes=8), 3)
                 .divergence_speeds()[0])
    for h in (5e-5, 0.2):
        vd = float(jp.linear_model(jp.Plate(h=h), jp.PotentialFlow(circulation_modes=8), 3)
                   .divergence_speeds()[0])
        rel = abs(vd / (base * (h / float(SEED.h)) ** 1.5) - 1)
        record("load", f"h = {h} m", "V_d ~ h^1.5 exactly", f"{vd:.4g} m/s, rel {rel:.1e}",
               rel < 1e-10)
    for beta in (1 / 30, 30.0):
        model = jp.linear_model(jp.Plate(a=0.5, b=0.5 * beta),
                                jp.PotentialFlow(circulation_modes=10), 4)
        vd = np.asarray(model.divergence_speeds())
        smap = jp.stability_map(model, 1.5 * vd[0], num=41)
        ok = (smap.transitions[0].kind == "divergence"
              and abs(smap.transitions[0].speed / vd[0] - 1) < 1e-12)
        record("load", f"b/a = {beta:.3g}", "first transition is the exact divergence",
               f"{vd[0]:.4g} m/s", ok)
    for rho in (1.2, 1000.0, 13500.0):
        vd = float(jp.linear_model(SEED, jp.PotentialFlow(rho=rho, circulation_modes=8), 3)
                   .divergence_speeds()[0])
        rel = abs(vd / (base * math.sqrt(1000.0 / rho)) - 1)
        record("load", f"fluid density {rho} kg/m^3", "V_d ~ rho^-1/2 exactly",
               f"{vd:.4g} m/s, rel {rel:.1e}", rel < 1e-10)
    model = jp.linear_model(SEED, jp.PotentialFlow(circulation_modes=8), 3)
    smap = jp.stability_map(model, 1000.0, num=101)
    vf = smap.flutter_speed
    eigs = np.asarray(model.eigenvalues(100 * vf))
    sym = np.abs(np.sort(eigs.real) - np.sort(-eigs.real)).max() / np.abs(eigs).max()
    record("load", "100x the flutter speed", "finite, Hamiltonian symmetry, unstable",
           f"asymmetry {sym:.1e}", np.all(np.isfinite(eigs)) and sym < 1e-8
           and eigs.real.max() > 0)
    rom = jp.reduced_model(jp.linear_model(SEED, None, 3), jp.vonkarman_terms(SEED, 3))
    th0 = np.zeros(9)
    th0[0] = 2.0 * float(SEED.h)
    th0[4] = 0.5 * float(SEED.h)
    period = 2 * math.pi / float(rom.time_scale)
    t0 = time.perf_counter()
    sim = jp.simulate(rom, 0.0, th0, 0 * th0, 2000 * period, num_saves=201, rtol=1e-10,
                      atol=1e-12)
    dt = time.perf_counter() - t0
    e = np.array([float(rom.energy(z, 0.0)) for z in np.asarray(sim.z)])
    drift = np.abs(e - e[0]).max() / e[0]
    record("load", "2000 periods, 3 x 3 modes, amplitude 2h", "energy conserved",
           f"drift {drift:.1e}, {int(sim.num_steps)} steps ({dt:.1f} s)",
           bool(sim.successful) and drift < 1e-6)


# --------------------------------------------------------------------- faults


def fault_cases():
    coal = jp.linear_model(ALU, jp.PistonTheory(mach=2.0, aerodynamic_damping=False), 3)
    p = solve_critical_point(coal, "coalescence_flutter", 19.98, 81.67)
    record("fault", "singular bordered system at the guess", "an outcome, not a crash",
           result_name(p.result), result_name(p.result) == "singular_jacobian")
    model = jp.linear_model(SEED, jp.PotentialFlow(circulation_modes=4), 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        smap = jp.stability_map(model, 1e300, num=5)
    ok = result_name(smap.result) == "nonfinite" and not any(
        iv.stable for iv in smap.intervals if not iv.finite)
    record("fault", "stability map to 1e300 m/s (overflow)", "nonfinite, no stable NaN",
           result_name(smap.result), ok)
    p = solve_critical_point(model, "divergence", 50.0, max_steps=1)
    record("fault", "Newton with one step", "max_steps_reached", result_name(p.result),
           result_name(p.result) == "max_steps_reached")
    p = solve_critical_point(model, "coupled_mode_flutter", 3000.0, 500.0)
    record("fault", "flutter Newton to the w = 0 branch", "spurious_root",
           result_name(p.result), result_name(p.result) == "spurious_root")
    rom = jp.reduced_model(jp.linear_model(SEED, None, 2), jp.vonkarman_terms(SEED, 2))
    th = np.zeros(4)
    th[0] = 0.5 * float(SEED.h)
    sim = jp.simulate(rom, 0.0, th, 0 * th, 0.05, max_steps=5)
    record("fault", "integration out of steps", "integration_failed", result_name(sim.result),
           result_name(sim.result) == "integration_failed")
    terms = jp.vonkarman_terms(SEED, 2)
    traced = (
        ("NaN speed under vmap", "finite",
         lambda: jax.vmap(model.eigenvalues)(np.array([1.0, np.nan]))),
        ("NaN theta under jit", "theta",
         lambda: jax.jit(lambda t: terms(t))(np.array([np.nan, 0, 0, 0.0]))),
        ("h < 0 under jit", "thickness",
         lambda: jax.jit(lambda h: jp.linear_model(jp.Plate(h=h), None, 2)
                         .natural_frequencies())(-0.01)),
    )
    for name, needle, f in traced:
        try:
            jax.block_until_ready(f())
            ok, what = False, "returned a value"
        except Exception as err:  # noqa: BLE001 - the run-time error is the outcome
            ok, what = needle in str(err), f"{type(err).__name__} naming {needle!r}"
        record("fault", name, "raises at run time (eqx.error_if), naming the cause", what, ok)


# ----------------------------------------------------------------- bad inputs


def bad_input_cases():
    model = jp.linear_model(SEED, jp.PotentialFlow(circulation_modes=4), 2)
    rom = jp.reduced_model(jp.linear_model(SEED, None, 2), jp.vonkarman_terms(SEED, 2))
    th = np.zeros(4)
    th[0] = 1e-3
    nan = th.copy()
    nan[0] = np.nan
    sim = jp.simulate
    cases = [
        ("speed_guess", lambda: solve_critical_point(model, "divergence", np.ones(3))),
        ("speed_guess", lambda: solve_critical_point(model, "divergence", -5.0)),
        ("speed_guess", lambda: solve_critical_point(model, "divergence", np.inf)),
        ("frequency_guess", lambda: solve_critical_point(model, "coupled_mode_flutter", 300.0,
                                                         np.nan)),
        ("kind", lambda: solve_critical_point(model, "hopf", 300.0, 100.0)),
        ("kind", lambda: solve_critical_point(model, "chaos", 300.0)),
        ("theta", lambda: jp.vonkarman_force(SEED, nan)),
        ("theta", lambda: jp.vonkarman_force(SEED, th + 1j)),
        ("theta", lambda: jp.vonkarman_force(SEED, np.zeros(5))),
        ("rtol", lambda: sim(rom, 0.0, th, 0 * th, 1e-3, rtol=-1.0)),
        ("atol", lambda: sim(rom, 0.0, th, 0 * th, 1e-3, atol=0.0)),
        ("max_steps", lambda: sim(rom, 0.0, th, 0 * th, 1e-3, max_steps=0)),
        ("theta0", lambda: sim(rom, 0.0, np.stack([th, th]), 0 * th, 1e-3)),
        ("duration", lambda: sim(rom, 0.0, th, 0 * th, -1.0)),
        ("speed", lambda: sim(rom, np.nan, th, 0 * th, 1e-3)),
        ("order", lambda: jp.hypersingular_matrix(1.0, 1.0, 32, order=20)),
        ("aspect ratio", lambda: jp.hypersingular_matrix(1e-300, 1.0, 2)),
        ("aspect ratio", lambda: jp.linear_model(jp.Plate(a=1e-300),
                                                 jp.PotentialFlow(circulation_modes=4), 2)),
        ("v_max", lambda: jp.stability_map(model, -1.0)),
        ("num", lambda: jp.stability_map(model, 800.0, num=1)),
        ("speeds", lambda: jp.eigenvalue_sweep(model, [np.nan])),
        ("h", lambda: jp.Plate(h=-1e-3)),
        ("nu", lambda: jp.Plate(nu=0.7)),
    ]
    for name, call in cases:
        try:
            call()
            ok, what = False, "no error"
        except ValueError as err:
            ok, what = name in str(err), "ValueError"
        except Exception as err:  # noqa: BLE001
            ok, what = False, type(err).__name__
        record("bad input", name, "ValueError naming the argument", what, ok)


def main():
    if "--counts" in sys.argv:  # the experiment alone, as JSON (baseline runs)
        print(json.dumps(newton_counts(True)))
        return 0
    baseline = sys.argv[sys.argv.index("--baseline") + 1] if "--baseline" in sys.argv else None
    t0 = time.perf_counter()
    columns = newton_experiment(baseline)
    load_cases()
    fault_cases()
    bad_input_cases()
    total = time.perf_counter() - t0
    groups = {"load": "load held", "fault": "faults survived", "bad input": "bad inputs tried"}
    command = "python benchmarks/stress/run_stress.py"
    if baseline:
        command += " --baseline <checkout>"
    lines = ["# Stress results (issue 8)", "",
             f"`{command}`, {total:.0f} s on a shared 2-core machine. A case passes when "
             "its check holds; `wrong answers returned` counts failed checks and points "
             "reported converged that are not what was asked for.",
             "", "| measure | passed / tried |", "| --- | --- |"]
    for g, label in groups.items():
        sel = [r for r in rows if r[0] == g]
        lines.append(f"| {label} | {sum(r[4] for r in sel)} / {len(sel)} |")
    failed = sum(not r[4] for r in rows)
    lines.append(f"| wrong answers returned | {failed} |")
    head = ["system", "start frequency"]
    keys = [k for k in ("baseline", "alone", "checked") if k in columns]
    commit = ""
    if baseline:
        commit = subprocess.run(["git", "-C", baseline, "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True).stdout.strip()
    names = {"baseline": f"baseline (commit {commit or baseline})",
             "alone": "defining system alone",
             "checked": "with the host check"}
    lines += ["", "Newton from far starts: converged / wrong (not an onset or end of the "
              "exact stability map).", "",
              "| " + " | ".join(head + [names[k] for k in keys]) + " |",
              "| " + " | ".join(["---"] * (len(head) + len(keys))) + " |"]
    for i, row in enumerate(columns["checked"]):
        cells = [f"{columns[k][i][2]} / {columns[k][i][3]}" for k in keys]
        lines.append("| " + " | ".join(row[:2] + cells) + " |")
    lines += ["", "| group | case | check | figure | ok |", "| --- | --- | --- | --- | --- |"]
    for g, case, check, figure, ok in rows:
        lines.append(f"| {g} | {case} | {check} | {figure} | {'yes' if ok else 'NO'} |")
    with open(os.path.join(HERE, "results.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines[:20]))
    return 0 if failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
