"""Stress run (issues 8 and 23): the long cases of the stress suite, with a summary.

    python benchmarks/stress/run_stress.py        # writes benchmarks/stress/results.md
    python benchmarks/stress/run_stress.py --only "round two"   # one group (repeatable)

A group run alone replaces its own rows in results.md; the other groups' rows stay,
with the command and the date of the run that made them.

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
- Round two (issue 23): one case per reproduction of issue 23, through the public
  API or the command line (a subprocess on the checkout this script imports), each
  against an independent answer: sweeps across a mode switch against each design's
  own stability map, periods against the minimal one, results kept when a figure
  fails, checks under `jit`, infeasible and badly set studies, piston JSON, bad
  scenes, paths and sizes refused (exit 2, the field named) before JAX is imported.
"""

import inspect
import json
import logging
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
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


# ---------------------------------------------------------- round two (issue 23)

CHECKOUT = os.path.dirname(os.path.dirname(os.path.abspath(jp.__file__)))
# Runs the command line in-process and reports whether JAX was imported by the time
# `main` returned (a refusal must come before the computation).
_MAIN = ("import sys; from jaxplate._app.cli import main; code = main(sys.argv[1:]); "
         "print('exit', code, 'jax' in sys.modules)")


def _cli(args, cwd, env=None, before_jax=False):
    """`(exit status, stdout, stderr, jax imported)` of `jaxplate ARGS` in a subprocess
    on the checkout that this script imports."""
    env = dict(os.environ, PYTHONPATH=CHECKOUT, **(env or {}))
    head = ["-c", _MAIN] if before_jax else ["-m", "jaxplate"]
    out = subprocess.run([sys.executable, *head, *map(str, args)], capture_output=True,
                         text=True, cwd=cwd, env=env, timeout=600)
    words = out.stdout.split()
    if before_jax and "exit" in words:
        i = len(words) - 1 - words[::-1].index("exit")
        return int(words[i + 1]), out.stdout, out.stderr, words[i + 2] == "True"
    return out.returncode, out.stdout, out.stderr, None


def _refused(call, needle, error=ValueError):
    """`(ok, what)`: `call()` raises `error` whose message contains `needle`."""
    try:
        call()
        return False, "no error"
    except error as err:
        return needle in str(err), f"{type(err).__name__} naming {needle!r}"
    except Exception as err:  # noqa: BLE001 - a different error is the finding
        return False, f"{type(err).__name__}: {str(err)[:60]}"


def _jit_refused(f, *args, needle=None):
    """A traced bad value must raise at run time (naming `needle`) or give NaN, not
    a finite-looking or infinite number."""
    try:
        out = np.asarray(jax.block_until_ready(jax.jit(f)(*args)))
    except Exception as err:  # noqa: BLE001 - the run-time error is the outcome
        named = needle is None or needle in str(err)
        return named, f"{type(err).__name__}" + (f" naming {needle!r}" if needle else "")
    return bool(np.all(np.isnan(out))), f"returned {np.ravel(out)[:4]}"


R2 = "round two"
SWITCH = {"name": "s", "modes": 3, "analyses": ["linear"],
          "plate": {"a": 0.5, "b": 0.5, "h": 0.02, "E": 2e11, "nu": 0.3, "rho": 7800},
          "fluid": {"model": "potential", "rho": 1000, "circulation_modes": 5,
                    "circulation_basis": "edge"}}


def r2_sweeps(tmp):
    """Item 1: each design's own first critical point, and the mode switch flagged."""
    import equinox as eqx

    design = jp.Scene.from_dict(SWITCH).design
    a_values = np.linspace(0.3, 1.2, 10)
    maps = [jp.stability_map(jp.build(eqx.tree_at(lambda d: d.plate.a, design, a), 3))
            for a in a_values]
    for quantity in ("flutter", "first_critical"):
        scene = dict(SWITCH, sweep={"parameters": {"plate.a": [0.3, 1.2, 10]},
                                    "quantity": quantity, "gradient": quantity == "flutter"})
        path = os.path.join(tmp, f"sweep-{quantity}.json")
        with open(path, "w") as fh:
            json.dump(scene, fh)
        out = os.path.join(tmp, f"sweep-{quantity}")
        code, _, err, _ = _cli(["sweep", path, "--out", out, "--quiet"], tmp)
        if code != 0:
            record(R2, f"sweep across a mode switch ({quantity})", "exit 0", f"exit {code}: "
                   f"{err.strip().splitlines()[-1][:80] if err.strip() else ''}", False)
            continue
        data = np.load(os.path.join(out, "sweep.npz"))
        with open(os.path.join(out, "sweep.json")) as fh:
            summary = json.load(fh)
        want = np.array([m.flutter_speed if quantity == "flutter"
                         else m.first_instability.speed for m in maps])
        rel = np.abs(data["values"] / want - 1)
        ok = summary["failed"] == 0 and bool(np.all(rel < 1e-7))
        figure = f"max rel. error {np.nanmax(rel):.1e} over 10 designs"
        if quantity == "flutter":
            flagged = a_values[np.asarray(data["mode_switch"], bool)]
            grads = np.asarray(data["gradients"])[:, 0]
            ok = ok and np.allclose(flagged, [1.0, 1.1]) and summary["mode_switch"] == 2 \
                and bool(np.isnan(grads[np.asarray(data["mode_switch"], bool)]).all())
            figure += f"; mode_switch at a = {', '.join(f'{a:.1f}' for a in flagged)}"
        record(R2, f"sweep across a mode switch ({quantity}), CLI",
               "each design's own stability_map value" + (
                   "; switch flagged, no gradient there" if quantity == "flutter" else ""),
               figure, ok)


def vdp(t, z, mu):
    x, y = z
    return jax.numpy.stack([y, mu * (1 - x * x) * y - x])


def r2_periodic(tmp):
    """Item 2: minimal periods, and no continuation from an equilibrium."""
    t_min = 6.663286859323130  # van der Pol, mu = 1 (published constant)
    o = jp.periodic_orbit(vdp, np.array([2.0, 0.0]), 13.3, 1.0, section=1)
    good = result_name(o.result) == "successful"
    record(R2, "van der Pol from (2, 0), period guess 13.3",
           "not a multiple of 6.6633 reported successful",
           f"{result_name(o.result)}, T = {float(o.period):.6f}",
           not good or abs(float(o.period) / t_min - 1) < 1e-8)
    lin = jp.linear_model(ALU, jp.PistonTheory(mach=2.0, rho=0.54), 2)
    rom = jp.reduced_model(lin, jp.vonkarman_terms(ALU, 2))
    cps = jp.critical_points(lin, float(jp.PistonTheory(mach=2.0, rho=0.54)
                                         .speed_for_lambda(ALU, 900.0)), num=41)
    hopf = [p for _, p in cps if p is not None and p.kind == "hopf"][0]
    c = jp.limit_cycle(rom, 1.1 * float(hopf.speed))
    long = jp.limit_cycle(rom, c.speed, guess=(np.asarray(c.orbit.states),
                                               1.5 * float(c.orbit.period)))
    good = result_name(long.result) == "successful"
    record(R2, "README piston panel's limit cycle at 1.1 V_H from 1.5 T",
           "not a multiple of the period (from a settled start) reported successful",
           f"{result_name(long.result)}, T = {float(long.period):.6g} s "
           f"(true {float(c.period):.6g} s)",
           result_name(c.result) == "successful"
           and (not good or abs(float(long.period) / float(c.period) - 1) < 1e-6))
    eq = jp.periodic_orbit(vdp, [1e-12, 0.0], 6.0, 1.0, section=1)
    ok, what = _refused(lambda: jp.continue_periodic_orbits(
        vdp, eq, 1.0, section=1, ds=0.02, p_min=0.5, p_max=1.5), "orbit")
    record(R2, f"continue_periodic_orbits from an equilibrium ({result_name(eq.result)})",
           "ValueError naming `orbit`", what, ok)
    ok, what = _refused(lambda: jp.hopf_verdict(lin.system(), hopf), "von Karman")
    record(R2, "hopf_verdict on a model without von Karman terms",
           "ValueError (no verdict at l1 = 0)", what, ok)
    # The bifurcation diagram of issue 23's item 2: each cycle against a limit cycle
    # found from a settled start at the same speed.
    out = os.path.join(tmp, "bif")
    code, stdout, err, _ = _cli(
        ["bifurcation", "--fluid", "piston", "--a", "0.5", "--b", "0.5", "--h", "1e-3",
         "--E", "7e10", "--rho", "2700", "--air-density", "0.54", "--modes", "2",
         "--lambda-max", "450", "--cycles", "3", "--rhombs", "1", "--quiet", "--plot", out],
        tmp)
    if code != 0:
        record(R2, "bifurcation diagram's cycles (piston panel)", "exit 0", f"exit {code}",
               False)
        return
    with open(os.path.join(out, "bifurcation.json")) as fh:
        cycles = json.load(fh)["limit_cycles"]
    got, true = [], []
    for cyc in cycles:
        ref = jp.limit_cycle(rom, cyc["speed"])
        got.append(cyc["frequency_hz"])
        true.append(float(ref.frequency) / (2 * np.pi))
    rel = np.abs(np.array(got) / np.array(true) - 1)
    record(R2, "bifurcation diagram's cycles (piston panel, --cycles 3), CLI",
           "each cycle's frequency that of a limit cycle from a settled start",
           f"{', '.join(f'{f:.2f}' for f in got)} Hz (true "
           f"{', '.join(f'{f:.2f}' for f in true)})",
           len(cycles) == 3 and bool(np.all(rel < 1e-5)))


def r2_results_first(tmp):
    """Item 3: a figure that cannot be drawn keeps the results (exit status 3)."""
    out = os.path.join(tmp, "nofig")
    scene = os.path.join(tmp, "small.json")
    with open(scene, "w") as fh:
        json.dump({"name": "small", "modes": 2, "fluid": {"circulation_modes": 6},
                   "speed_range": [0, 700], "samples": 21, "analyses": ["linear"]}, fh)
    code, _, err, _ = _cli(["run", scene, "--out", out], tmp, env={"MPLBACKEND": "nonsense"})
    stamp = os.path.join(out, "complete")
    files = []
    if os.path.exists(stamp):
        with open(stamp) as fh:
            files = json.load(fh).get("files", [])
    ok = (code == 3 and os.path.exists(os.path.join(out, "results.json"))
          and "results.json" in files and "Traceback" not in err)
    record(R2, "MPLBACKEND=nonsense jaxplate run (2 modes)", "results.json and `complete` "
           "written, exit 3, no traceback", f"exit {code}, stamp lists {len(files)} files",
           ok)


def r2_traced_checks():
    """Item 4: the same checks under `jit` as eager."""
    def divergence(r):
        return jp.linear_model(jp.Plate(), jp.PotentialFlow(rho=r, circulation_modes=6),
                               2).divergence_speeds()

    for r in (-1000.0, 0.0, float("nan")):
        ok, what = _jit_refused(divergence, r, needle="fluid density")
        record(R2, f"jit divergence_speeds at fluid rho = {r}",
               "error naming the density or NaN, never inf", what, ok)

    def damping(zeta):
        return jp.build(jp.Design(plate=jp.Plate(), damping_ratio=zeta), 2).damping

    ok, what = _jit_refused(damping, -0.5, needle="damping_ratios")
    record(R2, "jit damping matrix at damping_ratio = -0.5", "error or NaN", what, ok)

    def sound(c):  # the value a user reads (it sets the Mach labels)
        return jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes=4,
                                                             sound_speed=c), 2).fluid.sound_speed

    ok, what = _jit_refused(sound, -1.0, needle="sound_speed")
    record(R2, "jit model at sound_speed = -1", "error or NaN", what, ok)

    def piston(mach, rho):
        return jp.linear_model(jp.Plate(), jp.PistonTheory(mach=mach, rho=rho),
                               (3, 1)).speed_stiffness

    for mach, rho, needle in ((0.5, 1.2, "mach"), (2.0, 0.0, "gas density")):
        ok, what = _jit_refused(piston, mach, rho, needle=needle)
        record(R2, f"jit piston model at M = {mach}, rho = {rho}", "error or NaN", what, ok)

    def loads(nx):
        return jp.linear_model(jp.Plate(), None, 2, inplane_loads=(nx, 0.0)).stiffness

    ok, what = _jit_refused(loads, float("inf"), needle="Nx")
    record(R2, "jit model at in-plane load Nx = inf", "error or NaN", what, ok)
    ok, what = _refused(lambda: jp.Plate(h=True), "h")
    record(R2, "Plate(h=True)", "a boolean is not a number: error naming h", what, ok)


def r2_optimize(tmp):
    """Item 5: infeasible studies, optimizer settings, steps outside the domain."""
    import jax.numpy as jnp
    import optax

    scene = {"name": "opt", "plate": {"h": 0.02},
             "fluid": {"model": "potential", "rho": 1000, "circulation_modes": 4},
             "modes": 2, "speed_range": [0, 700], "samples": 21,
             "optimize": {"study": "min_mass", "variables": {"plate.h": [0.005, 0.03]},
                          "operating_speed": 5000, "margin": 0.1, "kinds": ["divergence"]}}
    path = os.path.join(tmp, "opt.json")
    with open(path, "w") as fh:
        json.dump(scene, fh)
    out = os.path.join(tmp, "opt")
    code, stdout, _, _ = _cli(["optimize", path, "--out", out, "--quiet"], tmp)
    hist = os.path.join(out, "history.json")
    result = None
    if os.path.exists(hist):
        with open(hist) as fh:
            result = json.load(fh).get("result")
    record(R2, "min_mass at 5000 m/s with h <= 0.03 (infeasible), CLI",
           "reports infeasible, exit non-zero, history written",
           f"exit {code}, result {result}", code not in (0, 2) and result == "infeasible")
    bad = dict(scene, optimize=dict(scene["optimize"], operating_speed=400,
                                    optimizer={"name": "adam", "learning_rate": -0.1}))
    with open(path, "w") as fh:
        json.dump(bad, fh)
    code, _, err, _ = _cli(["optimize", path, "--out", out, "--quiet"], tmp)
    record(R2, "adam learning rate -0.1, CLI", "exit 2 naming `optimizer`",
           f"exit {code}", code == 2 and "`optimizer" in err)
    Evaluation, optimize = jp.Evaluation, jp.optimize
    ok, what = _refused(lambda: optimize(lambda p, s: Evaluation(p["x"] ** 2),
                                         {"x": jnp.asarray(0.5)},
                                         optimizer=optax.adam(-0.1), progress=False),
                        "learning rate")
    record(R2, "optimize(optimizer=optax.adam(-0.1))", "ValueError naming the learning rate",
           what, ok)

    def fn(p, s):  # the plate refuses h <= 0: a step there must be shortened
        plate = jp.Plate(h=jax.lax.stop_gradient(p["h"]))
        return Evaluation(100.0 * (p["h"] - 1e-2) ** 2 + 0.0 * plate.rho)

    try:
        r = optimize(fn, {"h": jnp.asarray(0.02)}, max_steps=60, progress=False)
        h = float(r.params["h"])
        ok = result_name(r.result) == "successful" and abs(h / 1e-2 - 1) < 1e-4 \
            and len(r.history["params"]) > 1
        what = f"{result_name(r.result)}, h = {h:.6g} (minimiser 0.01)"
    except Exception as err:  # noqa: BLE001 - an abort is the finding
        ok, what = False, type(err).__name__
    record(R2, "a step to h < 0 (from h = 0.02, minimiser 0.01)",
           "shortened, study goes on to the minimiser", what, ok)


def r2_piston_json(tmp):
    """Item 6: piston theory's JSON reports lambda, q and rho_c, no model speed."""
    code, stdout, _, _ = _cli(
        ["flutter", "--json", "--fluid", "piston", "--no-aero-damping", "--modes", "2",
         "--a", "0.5", "--b", "0.5", "--h", "0.001", "--E", "7e10", "--rho", "2700",
         "--lambda-max", "600", "--samples", "41", "--no-sensitivities"], tmp)
    try:
        p = json.loads(stdout)["critical_points"][0]
    except (ValueError, KeyError, IndexError):
        record(R2, "jaxplate flutter --fluid piston --json", "JSON", f"exit {code}", False)
        return
    lam = 63 * np.pi**4 / 16  # two chordwise modes, square plate, undamped
    D = 7e10 * 0.001**3 / (12 * (1 - 0.3**2))
    q = lam * math.sqrt(3) * D / (2 * 0.5**3)
    ok = (code == 0 and "speed" not in p and abs(p["lambda"] / lam - 1) < 1e-8
          and abs(p["q"] / q - 1) < 1e-8 and abs(p["rho_c"] / (2 * q / 680.0**2) - 1) < 1e-8)
    record(R2, "jaxplate flutter --fluid piston --json (M = 2)",
           "lambda = 63 pi^4 / 16, q, rho_c exact; no model speed",
           f"lambda {p.get('lambda', float('nan')):.6f}, speed "
           f"{'reported' if 'speed' in p else 'absent'}", ok)


def r2_scenes(tmp):
    """Item 7: bad scenes, paths and sizes exit 2 naming the field, before JAX."""
    def scene_file(data, name=None):  # each case its own file
        path = os.path.join(tmp, name or f"scene-{len(os.listdir(tmp))}.json")
        with open(path, "w") as fh:
            fh.write(data if isinstance(data, str) else json.dumps(data))
        return path

    afile = scene_file("", "afile")
    cases = [
        ("scene [1, 2]", ["run", scene_file("[1, 2]")], "JSON object"),
        ("scene null", ["run", scene_file("null")], "JSON object"),
        ('"analyses": 5', ["run", scene_file({"analyses": 5})], "`analyses`"),
        ('"inplane_loads": 5', ["run", scene_file({"inplane_loads": 5})], "`inplane_loads`"),
        ('"name": 5', ["run", scene_file({"name": 5})], "`name`"),
        ('"h": true', ["run", scene_file({"plate": {"h": True}})], "`plate.h`"),
        ('"h": null', ["run", scene_file({"plate": {"h": None}})], "`plate.h`"),
        ('"damping_ratio": -0.5', ["run", scene_file({"damping_ratio": -0.5})],
         "`damping_ratio`"),
        ("nesting 100000 deep", ["run", scene_file("[" * 100000 + "]" * 100000)],
         "nested too deeply"),
        ("bifurcation --cycles 0", ["bifurcation", "--cycles", "0"], "`--cycles`"),
        ("--out a file", ["run", scene_file({"modes": 2}), "--out", afile], "`--out`"),
        ("--out under a file", ["run", scene_file({"modes": 2}), "--out", afile + "/sub"],
         "`--out`"),
        ("200 x 200 plate modes", ["run", scene_file({"modes": 200})], "`modes`"),
        ("20 x 20 modes, 200 circulation modes",
         ["run", scene_file({"modes": 20, "fluid": {"circulation_modes": 200}})],
         "`fluid.circulation_modes`"),
        ('"samples": 100000000', ["run", scene_file({"samples": 100_000_000})], "`samples`"),
        ("stability --samples 100000000", ["stability", "--samples", "100000000"],
         "`--samples`"),
    ]
    for name, args, needle in cases:
        code, _, err, jax_in = _cli(args, tmp, before_jax=True)
        ok = code == 2 and jax_in is False and needle in err and "Traceback" not in err
        record(R2, name, f"exit 2 naming {needle} before JAX is imported",
               f"exit {code}, JAX {'imported' if jax_in else 'not imported'}"
               + ("" if needle in err else ", field not named"), ok)
    # A scene's name is a label: the folder stays inside results/.
    for name in ("../../escaped_dir", "/tmp/jaxplate-stress-abs"):
        cwd = os.path.join(tmp, "names", "x", "y")
        os.makedirs(cwd, exist_ok=True)
        scene = scene_file({"name": name, "modes": 2, "fluid": {"circulation_modes": 6},
                            "speed_range": [0, 700], "samples": 21,
                            "analyses": ["linear"]}, "named.json")
        before = set(os.listdir(os.path.join(tmp, "names")))
        outside = os.path.exists(name) if os.path.isabs(name) else False
        code, _, _, _ = _cli(["run", scene, "--quiet"], cwd, env={"MPLBACKEND": "Agg"})
        inside = [d for d in os.listdir(os.path.join(cwd, "results"))
                  if os.path.exists(os.path.join(cwd, "results", d, "results.json"))] \
            if os.path.isdir(os.path.join(cwd, "results")) else []
        escaped = set(os.listdir(os.path.join(tmp, "names"))) - before or (
            os.path.isabs(name) and not outside and os.path.exists(name))
        record(R2, f'"name": "{name}"', "results inside results/, nothing outside",
               f"exit {code}, results/{inside[0] if inside else '?'}",
               code == 0 and len(inside) == 1 and not escaped)
        shutil.rmtree(os.path.join(cwd, "results"), ignore_errors=True)


def round_two_cases():
    # The refusals under `jit` are the outcome: keep JAX's logged tracebacks out.
    logging.getLogger("jax._src.callback").setLevel(logging.CRITICAL)
    with tempfile.TemporaryDirectory(prefix="stress-r2-") as tmp:
        r2_scenes(tmp)
        r2_piston_json(tmp)
        r2_traced_checks()
        r2_results_first(tmp)
        r2_optimize(tmp)
        r2_periodic(tmp)
        r2_sweeps(tmp)


GROUPS = {"newton": "Newton from far starts", "load": "load held",
          "fault": "faults survived", "bad input": "bad inputs tried",
          "round two": "round two (issue 23)"}
CASES = "| group | case | check | figure | ok |"
RUNS = "| group | passed / tried | command | when and where |"


def _cells(line):
    return [c.strip() for c in line.strip().strip("|").split("|")]


def read_previous(path):
    """`(runs, cases, newton)` of an earlier results.md: the runs table's rows by
    group, the case rows, and the far-start table's lines (kept for groups not run)."""
    if not os.path.exists(path):
        return {}, [], []
    with open(path) as fh:
        lines = fh.read().splitlines()
    runs, cases, newton = {}, [], []
    if RUNS in lines:
        for line in lines[lines.index(RUNS) + 2:]:
            if not line.startswith("|"):
                break
            cells = _cells(line)
            if cells[0] in GROUPS.values():
                runs[next(k for k, v in GROUPS.items() if v == cells[0])] = cells
    if CASES in lines:
        cases = [tuple(_cells(ln)) for ln in lines[lines.index(CASES) + 2:]
                 if ln.startswith("|")]
    start = next((k for k, ln in enumerate(lines) if ln.startswith("Newton from far")), None)
    if start is not None:
        stop = start + 2
        while stop < len(lines) and lines[stop].startswith("|"):
            stop += 1
        newton = lines[start:stop]
    if not runs and cases:  # the issue 8 file: one command for all its groups
        command = lines[2].split("`")[1] if "`" in lines[2] else "?"
        log = subprocess.run(["git", "-C", HERE, "log", "-1", "--format=%h %cs", "--",
                              "results.md"], capture_output=True, text=True).stdout.split()
        when = (f"committed {log[1]} (commit {log[0]}), " if log else "") + \
            lines[2].split(",")[1].strip().split(".")[0]
        for key in GROUPS:
            sel = [c for c in cases if c[0] == key]
            if sel:
                passed = sum(c[4] == "yes" for c in sel)
                runs[key] = [GROUPS[key], f"{passed} / {len(sel)}", f"`{command}`", when]
    return runs, cases, newton


def machine(t_start, load_start):
    """The machine, its load at the start and end, and the run's time."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    load = os.getloadavg()[0]
    return (f"{os.cpu_count()} cores ({cpu}), load average {load_start:.1f} at the start "
            f"and {load:.1f} at the end, {time.perf_counter() - t_start:.0f} s")


def selected(only):
    """The groups `--only` names (a group matches a prefix of its name)."""
    if not only:
        return list(GROUPS)
    keys = [k for k in GROUPS if any(k.startswith(o.lower()) or o.lower().startswith(k)
                                     for o in only)]
    unknown = [o for o in only if not any(k.startswith(o.lower()) or o.lower().startswith(k)
                                          for k in GROUPS)]
    if unknown:
        raise SystemExit(f"--only: unknown group {unknown[0]!r}; the groups are "
                         + ", ".join(repr(k) for k in GROUPS))
    return keys


def main():
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--baseline", metavar="CHECKOUT",
                        help="also run the far-start experiment on this checkout")
    parser.add_argument("--counts", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--only", action="append", metavar="GROUP",
                        help="run only this group (repeatable): " + ", ".join(GROUPS))
    args = parser.parse_args()
    if args.counts:  # the experiment alone, as JSON (baseline runs)
        print(json.dumps(newton_counts(True)))
        return 0
    keys = selected(args.only)
    t0, load0 = time.perf_counter(), os.getloadavg()[0]
    commit = subprocess.run(["git", "-C", CHECKOUT, "describe", "--always", "--dirty"],
                            capture_output=True, text=True).stdout.strip()  # as run
    columns = None
    runners = {"newton": lambda: newton_experiment(args.baseline), "load": load_cases,
               "fault": fault_cases, "bad input": bad_input_cases, "round two": round_two_cases}
    for key in keys:
        out = runners[key]()
        columns = out if key == "newton" else columns
    path = os.path.join(HERE, "results.md")
    runs, cases, newton = read_previous(path)
    command = "python benchmarks/stress/run_stress.py"
    command += "".join(f' --only "{k}"' for k in keys) if args.only else ""
    command += " --baseline <checkout>" if args.baseline else ""
    when = (time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()) + f", commit {commit}, "
            + machine(t0, load0))
    new = [(g, c, k, f, "yes" if ok else "NO") for g, c, k, f, ok in rows]
    cases = [c for c in cases if c[0] not in keys] + new
    cases.sort(key=lambda c: list(GROUPS).index(c[0]) if c[0] in GROUPS else len(GROUPS))
    for key in keys:
        sel = [c for c in new if c[0] == key]
        runs[key] = [GROUPS[key], f"{sum(c[4] == 'yes' for c in sel)} / {len(sel)}",
                     f"`{command}`", when]
    tried = len(cases)
    passed = sum(c[4] == "yes" for c in cases)
    lines = ["# Stress results (issues 8 and 23)", "",
             "A case passes when its check holds: the answer agrees with an independent "
             "one (a closed form, a stability map, a fresh solve from another start), or "
             "the input is refused naming the field. A failed check counts as a wrong "
             "answer returned as good. Each group's row says which command ran it, when "
             "and on which machine.", "",
             RUNS, "| --- | --- | --- | --- |"]
    lines += ["| " + " | ".join(runs[k]) + " |" for k in GROUPS if k in runs]
    lines += [f"| all | {passed} / {tried} | | |", "",
              f"**{tried} cases tried, {tried - passed} wrong answers returned as good.**", ""]
    if "newton" in keys:
        head = ["system", "start frequency"]
        cols = [k for k in ("baseline", "alone", "checked") if k in columns]
        base = ""
        if args.baseline:
            base = subprocess.run(["git", "-C", args.baseline, "rev-parse", "--short", "HEAD"],
                                  capture_output=True, text=True).stdout.strip()
        names = {"baseline": f"baseline (commit {base or args.baseline})",
                 "alone": "defining system alone", "checked": "with the host check"}
        newton = ["Newton from far starts: converged / wrong (not an onset or end of the "
                  "exact stability map).", "",
                  "| " + " | ".join(head + [names[k] for k in cols]) + " |",
                  "| " + " | ".join(["---"] * (len(head) + len(cols))) + " |"]
        for i, row in enumerate(columns["checked"]):
            cells = [f"{columns[k][i][2]} / {columns[k][i][3]}" for k in cols]
            newton.append("| " + " | ".join(row[:2] + cells) + " |")
    if newton:
        lines += newton + [""]
    lines += [CASES, "| --- | --- | --- | --- | --- |"]
    lines += ["| " + " | ".join(c) + " |" for c in cases]
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines[:14]))
    print(f"README: {tried} stress cases, {tried - passed} wrong answers returned as good "
          f"(`{command}`; benchmarks/stress/results.md)")
    return 0 if all(ok for *_, ok in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
