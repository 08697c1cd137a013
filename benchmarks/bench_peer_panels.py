"""Side by side with a peer: undamped piston-theory flutter of simply supported
plates, jaxplate against `panels` (PyPI, semi-analytical Ritz with Bardell
polynomials; no critical-point solver, no gradients).

Issue 11, item 5. Two plates (aluminium, h = 1 mm, E = 70 GPa, nu = 0.3,
rho = 2700 kg/m^3): square a = b = 0.5 m (converged lambda_cr = 512.651) and
a/b = 2, a = 0.5 m streamwise, b = 0.25 m (1106.649); M = 2, undamped
(`aerodynamic_damping=False`), lambda = 2 q a^3 / (beta D) = rho U^2 a^3 /
(sqrt(M^2 - 1) D). For each of the accuracies 0.1 % and 0.01 % each code is run at
the cheapest basis that reaches it, and the warm time from the plate to lambda_cr
is measured (minimum of rounds; the codes alternate within each round, so load
from other jobs hits both alike).

What is timed, from the same start information (the two-mode closed form
lambda_2 = 9 pi^4 (5 + 2 r^2)/16, r = a/b, and its coalescence frequency):

- jaxplate, jit (headline): `linear_model(plate, air, (nx, 1))` (spanwise modes
  decouple under piston theory) + `solve_critical_point(model,
  "coalescence_flutter", V(lambda_2), w_2)` (Newton on the coalescence defining
  system, to machine precision), the two compiled whole by `equinox.filter_jit`
  with the plate traced. Under jit there is no host-side onset check; the point
  is checked once outside the timing (converged, equal to the host route's
  verified point to 1e-9).
- jaxplate, host: the same two calls as the README shows them, not under a jit of
  the caller's: the model's compiled pieces, then `solve_critical_point`'s one
  compiled program (Newton with its residual history, and the default onset check:
  eigenvalues either side of the point), dispatched from Python.
- jaxplate, map: the README's route, `critical_points(model, V(lambda_hi),
  num=41)` (eigenvalue sweep to lambda_hi = 1500 / 3000, then Newton); shown for
  reference.
- compile time of each jaxplate route = first call - warm call, reported
  separately (the host route compiles anew for each new nx; the first nx of the
  run also pays the one-off compilation shared by all).
- panels, lean: `Shell(...)`, `calc_kC`, `calc_kM` (rotary inertia off:
  `lam.intrhoz2 = 0` between kC and kM, kC rebuilds the laminate), `calc_kA` once
  at beta = D/a^3 (kA is linear in beta, so K + lambda kA1 is the aerodynamic
  stiffness at lambda); the w block of the matrices (membrane dofs decouple for
  a flat single-ply plate; the zero rows of the simply supported flags
  dropped), reduced by the Cholesky factor of M; then the sweep of panels' own
  test (tests/tests_shell/test_aero.py: eigenvalues against beta, the first with a
  complex frequency) in steps of 0.1 lambda_2 upward from lambda_2, and bisection
  of "any complex eigenvalue" until the bracket is 0.2 x the target accuracy
  (the midpoint then lies within 0.1 x target of panels' own lambda_cr). Dense
  `numpy.linalg.eigvals` per evaluation. This is faster than panels' documented
  route (about 20x here): the stronger baseline.
- panels, idiomatic: the same sweep + bisection with `structsolve.freq(kC +
  lambda kA1, kM, sparse_solver=True)` on all 3 m n dofs, as panels' test does
  (panels' documented route).
- panels runs in a child process without JAX (see `PanelsWorker`), which times
  each call itself.
- baseline: the map route at the baseline commit (`--baseline PATH`, default
  the checkout /tmp/jp_base_b69d0c2), warm, in a child process with that
  checkout on `PYTHONPATH`, beside the same route of this tree in a child
  process alike (alternating, minimum of both runs).
- first result: a fresh process at a mode count no process compiled before
  (no persistent cache), from its start (imports included) to the first
  critical point: piston theory by `critical_points` at the row's nx, potential
  flow (the seed plate in water, `critical_points` at 3 x 3 modes, num = 41);
  panels' fresh process to its first lean result. Also for the baseline.

Ratios are panels time / jaxplate time for each pair of routes. The basis of
each code is the cheapest in a convergence table computed here (panels: m x n
Bardell terms, n = 5, as n = 6 gives the same lambda_cr and n = 4 misses 0.1 %;
jaxplate: nx chordwise sines): jaxplate's error below the target (its Newton is
exact), panels' below 0.9 x target (the bisection takes the rest).

Run: python benchmarks/bench_peer_panels.py [--record]   (about 3-4 minutes on
2 cores, most of it jaxplate compiling the mode counts of the convergence tables);
`--cold [--repeats 2] [--record]`: the first results alone (`cold_main`).
"""

import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np

try:
    import panels
    from panels.shell import Shell
    from structsolve import freq
    PANELS = getattr(panels, "__version__", "?")
    PANELS_ERROR = None
except Exception as exc:  # noqa: BLE001 - report, run jaxplate alone
    PANELS = None
    PANELS_ERROR = repr(exc)

jax = jp = AIR = None  # imported by _load_jax(): not in the panels worker, see below


def _load_jax():
    global jax, jp, AIR
    import jax as _jax

    _jax.config.update("jax_enable_x64", True)
    import jaxplate as _jp

    jax, jp = _jax, _jp
    AIR = jp.PistonTheory(mach=2.0, rho=0.54, aerodynamic_damping=False)


E, NU, RHO, H = 7e10, 0.3, 2700.0, 1e-3
D = E * H**3 / (12 * (1 - NU**2))
G = E / (2 * (1 + NU))
PLATES = {
    "square": dict(a=0.5, b=0.5, ref=512.651, lam_hi=1500.0),
    "a/b = 2": dict(a=0.5, b=0.25, ref=1106.649, lam_hi=3000.0),
}
TARGETS = (1e-3, 1e-4)
ROUNDS = 9
BASELINE = (sys.argv[sys.argv.index("--baseline") + 1] if "--baseline" in sys.argv
            else "/tmp/jp_base_b69d0c2")


def two_mode_start(a, b):
    """lambda_2 and the coalescence frequency (rad/s) of the (1,1)-(2,1) pair."""
    r = a / b
    lam2 = 9 * math.pi**4 * (5 + 2 * r * r) / 16
    w2 = D / (RHO * H) * (math.pi / a) ** 4 * ((1 + r * r) ** 2 + (4 + r * r) ** 2) / 2
    return lam2, math.sqrt(w2)


# ------------------------------------------------------------------ jaxplate


def jp_plate(a, b):
    return jp.Plate(a=a, b=b, h=H, E=E, nu=NU, rho=RHO)


def jp_direct(a, b, nx):
    plate = jp_plate(a, b)
    lam2, w2 = two_mode_start(a, b)
    model = jp.linear_model(plate, AIR, (nx, 1))
    p = jp.solve_critical_point(model, "coalescence_flutter",
                                float(AIR.speed_for_lambda(plate, lam2)), w2)
    if not bool(p.converged):
        raise RuntimeError(p.status)
    return float(AIR.dynamic_pressure_parameter(plate, p.speed)), int(p.num_steps)


def jp_jitted(a, b, nx):
    """The same solve compiled whole: `equinox.filter_jit` of plate -> (model,
    Newton from the two-mode start), the plate traced (a new plate reuses the
    compiled code; the start speed and frequency are constants of it). Under jit
    `solve_critical_point` runs optimistix's Newton inside XLA (no host round trip
    per step, no host-side onset check: the caller checks the returned point once,
    outside the timing). Returns (plate, compiled function)."""
    import equinox as eqx

    plate = jp_plate(a, b)
    lam2, w2 = two_mode_start(a, b)
    v0 = float(AIR.speed_for_lambda(plate, lam2))

    @eqx.filter_jit
    def solve(plate):
        model = jp.linear_model(plate, AIR, (nx, 1))
        p = jp.solve_critical_point(model, "coalescence_flutter", v0, w2)
        return AIR.dynamic_pressure_parameter(plate, p.speed), p.converged, p.num_steps

    return plate, solve


def jp_run_jitted(plate, solve):
    lam, ok, steps = jax.block_until_ready(solve(plate))
    return float(lam), bool(ok), int(steps)


def jp_map(a, b, nx, lam_hi):
    plate = jp_plate(a, b)
    model = jp.linear_model(plate, AIR, (nx, 1))
    cps = jp.critical_points(model, float(AIR.speed_for_lambda(plate, lam_hi)), num=41)
    p = [p for _, p in cps if p is not None and p.kind == "coalescence_flutter"][0]
    if not bool(p.converged):
        raise RuntimeError(p.status)
    return float(AIR.dynamic_pressure_parameter(plate, p.speed)), int(p.num_steps)


# ------------------------------------------------------------------ panels


def panels_matrices(a, b, m, n):
    s = Shell(a=a, b=b, m=m, n=n, stack=[0.0], plyt=H,
              laminaprop=(E, E, NU, G, G, G), rho=RHO)
    kC = s.calc_kC()
    s.lam.intrhoz2 = 0.0  # no rotary inertia (calc_kC rebuilt the laminate)
    kM = s.calc_kM()
    s.beta = D / a**3  # lambda = 1
    kA1 = s.calc_kA()
    return kC, kM, kA1


def _sweep_bisect(is_complex, lam2, rel_width):
    lo = lam2
    if is_complex(lo):
        raise RuntimeError("the two-mode start is already past flutter")
    hi, evals = lo + 0.1 * lam2, 1
    while not is_complex(hi):
        lo, hi, evals = hi, hi + 0.1 * lam2, evals + 1
        if hi > 10 * lam2:
            raise RuntimeError("no flutter found")
    evals += 1
    while hi - lo > rel_width * hi:
        mid = 0.5 * (lo + hi)
        if is_complex(mid):
            hi = mid
        else:
            lo = mid
        evals += 1
    return 0.5 * (lo + hi), evals


def _has_complex(ev):
    return bool(np.any(np.abs(ev.imag) > 1e-9 * np.max(np.abs(ev))))


def panels_lean(a, b, m, n, target):
    kC, kM, kA1 = panels_matrices(a, b, m, n)
    K, M, A = kC.toarray(), kM.toarray(), kA1.toarray()
    w = np.arange(2, K.shape[0], 3)  # dofs u, v, w per term: the w block
    keep = w[np.abs(np.diag(K)[w]) > 0]
    ix = np.ix_(keep, keep)
    Li = np.linalg.inv(np.linalg.cholesky(M[ix]))
    Kt, At = Li @ K[ix] @ Li.T, Li @ A[ix] @ Li.T
    lam2, _ = two_mode_start(a, b)
    lam, evals = _sweep_bisect(lambda l: _has_complex(np.linalg.eigvals(Kt + l * At)),
                               lam2, 0.2 * target)
    return lam, evals, len(keep)


def panels_idiomatic(a, b, m, n, target):
    kC, kM, kA1 = panels_matrices(a, b, m, n)
    lam2, _ = two_mode_start(a, b)

    def is_complex(l):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ev, _ = freq(kC + l * kA1, kM, sparse_solver=True, silent=True)
        return _has_complex(ev)

    lam, evals = _sweep_bisect(is_complex, lam2, 0.2 * target)
    return lam, evals, kC.shape[0]


def panels_converged(a, b, m, n, hi):
    """panels' lambda_cr at basis (m, n) to 1e-10 (for the convergence table)."""
    return panels_lean(a, b, m, n, 5e-10)[0]


# ------------------------------------------------------------------ driver


class PanelsWorker:
    """panels runs in a child process that never imports JAX: `Shell()` calls
    `gc.collect()` (in `_clear_matrices`), whose cost grows with the live Python
    objects of the process, and a process holding JAX and jaxplate makes it cost
    about 0.13 s per Shell here (measured once in-process below, for the record).
    The child times each call itself (`perf_counter` around the call)."""

    def __init__(self):
        self.proc = subprocess.Popen([sys.executable, os.path.abspath(__file__),
                                      "--panels-worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)

    def __call__(self, name, *args):
        self.proc.stdin.write(json.dumps([name, list(args)]) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("the panels worker died")
        reply = json.loads(line)
        if "error" in reply:
            raise RuntimeError(reply["error"])
        return reply["t"], reply["out"]

    def close(self):
        self.proc.stdin.close()
        self.proc.wait()


def _panels_worker():
    out = sys.stdout
    sys.stdout = sys.stderr  # anything panels prints stays off the reply channel
    fns = {"lean": panels_lean, "idiomatic": panels_idiomatic,
           "converged": panels_converged, "version": lambda: PANELS}
    for line in sys.stdin:
        name, args = json.loads(line)
        try:
            t0 = time.perf_counter()
            res = fns[name](*args)
            reply = {"t": time.perf_counter() - t0, "out": res}
        except Exception as exc:  # noqa: BLE001 - reported by the parent
            reply = {"error": repr(exc)}
        out.write(json.dumps(reply) + "\n")
        out.flush()


FIRST_RESULT = r"""
import sys, time
t0 = time.perf_counter()
import jax
jax.config.update("jax_enable_x64", True)
import jaxplate as jp
t_import = time.perf_counter() - t0
a, b, nx, lam_hi, flow = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), \
    float(sys.argv[4]), sys.argv[5]
if flow == "piston":
    air = jp.PistonTheory(mach=2.0, rho=0.54, aerodynamic_damping=False)
    plate = jp.Plate(a=a, b=b, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
    model = jp.linear_model(plate, air, (nx, 1))
    cps = jp.critical_points(model, float(air.speed_for_lambda(plate, lam_hi)), num=41)
else:
    model = jp.linear_model(jp.Plate(), jp.PotentialFlow(), nx)
    cps = jp.critical_points(model, num=41)
speed = [float(p.speed) for _, p in cps if p is not None and bool(p.converged)][0]
print(time.perf_counter() - t0, t_import, speed)
"""

MAP_WARM = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
import bench_peer_panels as bench
bench._load_jax()
out = []
for a, b, nx, lam_hi in json.loads(sys.argv[2]):
    bench.jp_map(a, b, nx, lam_hi)
    best = min(bench.local(lambda: bench.jp_map(a, b, nx, lam_hi))()[0] for _ in range(9))
    out.append([best, bench.jp_map(a, b, nx, lam_hi)[0]])
print(json.dumps(out))
"""


def child(code, args, path):
    """Run `code` in a fresh Python with `path` first on PYTHONPATH; its last line.
    It runs in `path` (a tree) or a scratch folder: `python -c` puts its working
    directory ahead of PYTHONPATH, so from a checkout's root every child imported
    that checkout's jaxplate, the baseline's included."""
    env = dict(os.environ, PYTHONPATH=path)
    with tempfile.TemporaryDirectory() as scratch:
        res = subprocess.run([sys.executable, "-c", code, *map(str, args)], env=env,
                             cwd=path if path and os.path.isdir(path) else scratch,
                             capture_output=True, text=True, check=True)
    return res.stdout.strip().splitlines()[-1]


def panels_first_result(a, b, m, n, target, route="lean"):
    """panels' fresh process (imports included) to its first result by `route`
    (`lean` or `idiomatic`, its documented `structsolve.freq` route), s."""
    here = os.path.dirname(os.path.abspath(__file__))
    code = (f"import time; t0 = time.perf_counter(); import sys; sys.path.insert(0, {here!r}); "
            f"import bench_peer_panels as b; b.panels_{route}({a!r}, {b!r}, {m}, {n}, "
            f"{target!r}); print(time.perf_counter() - t0)")
    return float(child(code, [], os.environ.get("PYTHONPATH", "")))


def local(fn):
    def timed():
        t0 = time.perf_counter()
        res = fn()
        return time.perf_counter() - t0, res
    return timed


def best_of(fns, rounds):
    """Minimum time of each function over `rounds`, the functions alternating.
    Each function returns (seconds, result)."""
    best = [np.inf] * len(fns)
    outs = [None] * len(fns)
    for _ in range(rounds):
        for i, fn in enumerate(fns):
            t, outs[i] = fn()
            best[i] = min(best[i], t)
    return best, outs


def cheapest(table, ref, target, margin):
    """The smallest basis whose error is below margin x target (jaxplate: 1, Newton
    is exact; panels: 0.9, the rest of the budget is the bisection's, whose
    midpoint lies within 0.1 x target)."""
    for key, lam in table:
        if abs(lam - ref) / ref < margin * target:
            return key, lam
    raise RuntimeError("no basis reaches the target")


def main():
    from _output import output_dir

    _load_jax()
    out = output_dir()
    worker = PanelsWorker() if PANELS is not None else None
    t_start = time.time()
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    report = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "load_average_at_start": load},
        "versions": {"jaxplate": getattr(jp, "__version__", "?"), "jax": jax.__version__,
                     "panels": PANELS, "numpy": np.__version__},
        "settings": {"E": E, "nu": NU, "rho": RHO, "h": H, "mach": 2.0,
                     "aerodynamic_damping": False, "rotary_inertia_panels": False,
                     "rounds": ROUNDS, "targets": TARGETS},
        "convergence": {}, "rows": [],
    }
    if PANELS is None:
        report["panels_error"] = PANELS_ERROR
        print("panels unavailable:", PANELS_ERROR)

    for name, pl in PLATES.items():
        a, b, ref, lam_hi = pl["a"], pl["b"], pl["ref"], pl["lam_hi"]
        # --- convergence tables (not timed)
        jp_table, compile_s = [], {}
        for nx in range(5, 19):
            t0 = time.perf_counter()
            lam, _ = jp_direct(a, b, nx)
            first = time.perf_counter() - t0
            jp_table.append((nx, lam))
            compile_s[nx] = first
            if abs(lam - ref) / ref < TARGETS[-1]:
                break
        print(name, "jaxplate (nx, lambda):", [(k, round(v, 4)) for k, v in jp_table],
              flush=True)
        conv = {"jaxplate_nx": [[k, v] for k, v in jp_table]}
        pn_table = []
        if PANELS is not None:
            for m in range(6, 17):
                lam = worker("converged", a, b, m, 5, lam_hi)[1]
                pn_table.append(((m, 5), lam))
                if abs(lam - ref) / ref < 0.9 * TARGETS[-1]:
                    break
            # panels' converged value (its own limit) against the reference
            limit = worker("converged", a, b, 14, 8, lam_hi)[1]
            conv["panels_m_n5"] = [[list(k), v] for k, v in pn_table]
            conv["panels_limit_m14_n8"] = limit
            print(name, "panels (m, n=5):", [(k[0], round(v, 4)) for k, v in pn_table],
                  "limit (14, 8):", round(limit, 4), flush=True)
        report["convergence"][name] = conv

        for target in TARGETS:
            nx, _ = cheapest(jp_table, ref, target, 1.0)
            row = {"plate": name, "a": a, "b": b, "reference": ref, "target": target,
                   "jaxplate_nx": nx}
            # compile: first call of this nx (in the table above) - warm call
            plate_j, solve_j = jp_jitted(a, b, nx)
            t0 = time.perf_counter()
            first_j = jp_run_jitted(plate_j, solve_j)
            first_j_s = time.perf_counter() - t0
            assert first_j[1], first_j  # Newton converged under jit
            fns = [local(lambda: jp_direct(a, b, nx)), local(lambda: jp_map(a, b, nx, lam_hi)),
                   local(lambda: jp_run_jitted(plate_j, solve_j))]
            jp_map(a, b, nx, lam_hi)  # compile the map route of this nx (not timed)
            if PANELS is not None:
                (m, n), _ = cheapest(pn_table, ref, target, 0.9)
                row.update(panels_m=m, panels_n=n)
                fns += [lambda: worker("lean", a, b, m, n, target),
                        lambda: worker("idiomatic", a, b, m, n, target)]
                # (indices: 0 host, 1 map, 2 jit, 3 panels lean, 4 panels freq)
            best, outs = best_of(fns, ROUNDS)
            lam_d, steps = outs[0]
            row.update(jaxplate_lambda=lam_d, jaxplate_error=(lam_d - ref) / ref,
                       jaxplate_newton_steps=steps, jaxplate_warm_s=best[0],
                       jaxplate_compile_s=compile_s[nx] - best[0],
                       jaxplate_map_lambda=outs[1][0], jaxplate_map_warm_s=best[1],
                       jaxplate_jit_lambda=outs[2][0], jaxplate_jit_converged=outs[2][1],
                       jaxplate_jit_newton_steps=outs[2][2], jaxplate_jit_warm_s=best[2],
                       jaxplate_jit_compile_s=first_j_s - best[2])
            # the jitted point, checked once outside the timing: converged, and the
            # host route's (onset-verified) point
            assert outs[2][1] and abs(outs[2][0] - lam_d) < 1e-9 * lam_d, (outs[2], lam_d)
            if PANELS is not None:
                lam_p, evals, size = outs[3]
                lam_i, evals_i, size_i = outs[4]
                row.update(panels_lambda=lam_p, panels_error=(lam_p - ref) / ref,
                           panels_eigensolves=evals, panels_size=size,
                           panels_warm_s=best[3], panels_idiomatic_lambda=lam_i,
                           panels_idiomatic_eigensolves=evals_i,
                           panels_idiomatic_size=size_i, panels_idiomatic_warm_s=best[4])
                for route, k in (("jit", 2), ("host", 0)):
                    row[f"ratio_lean_over_{route}"] = best[3] / best[k]
                    row[f"ratio_freq_over_{route}"] = best[4] / best[k]
                for key in ("jaxplate_error", "panels_error"):
                    assert abs(row[key]) < target, (name, target, key, row[key])
            report["rows"].append(row)
            print(json.dumps(row), flush=True)

    # --- baseline (b69d0c2) against this tree, and first results in fresh processes
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    bench_dir = os.path.join(here, "benchmarks")
    cases = [[x["a"], x["b"], x["jaxplate_nx"], PLATES[x["plate"]]["lam_hi"]]
             for x in report["rows"]]
    trees = {"this": here}
    if os.path.isdir(BASELINE):
        trees["baseline"] = BASELINE
    warm = {k: [np.inf] * len(cases) for k in trees}
    for _ in range(2):
        for key, path in trees.items():
            times = json.loads(child(MAP_WARM, [bench_dir, json.dumps(cases)], path))
            warm[key] = [min(w, t[0]) for w, t in zip(warm[key], times)]
    # a mode count no process of the run has compiled: one above the row's
    for row, case, k in zip(report["rows"], cases, range(len(cases))):
        row["jaxplate_map_warm_this_child_s"] = warm["this"][k]
        if "baseline" in warm:
            row["baseline_map_warm_s"] = warm["baseline"][k]
        for key, path in trees.items():
            t, t_imp, _ = child(FIRST_RESULT, [case[0], case[1], case[2] + 1, case[3],
                                               "piston"], path).split()
            row[f"{key}_first_result_s"], row[f"{key}_import_s"] = float(t), float(t_imp)
        if PANELS is not None:
            row["panels_first_result_s"] = panels_first_result(
                case[0], case[1], row["panels_m"] + 1, row["panels_n"], row["target"])
    report["first_result_water"] = {
        key: float(child(FIRST_RESULT, [0, 0, 3, 0, "water"], path).split()[0])
        for key, path in trees.items()}
    report["baseline"] = BASELINE

    if worker is not None:
        # the in-process artefact (see PanelsWorker), once, for the record
        best, _ = best_of([local(lambda: panels_lean(0.5, 0.5, 8, 5, 1e-3))], 3)
        report["panels_lean_in_jax_process_s"] = best[0]
        worker.close()
    report["seconds"] = time.time() - t_start
    try:
        report["machine"]["load_average_at_end"] = os.getloadavg()
    except OSError:
        pass
    (out / "peer_panels.json").write_text(json.dumps(report, indent=2))
    (out / "peer_panels.md").write_text(markdown(report))
    print(markdown(report))


def markdown(r):
    lines = [
        "# Side by side with panels: undamped piston-theory lambda_cr",
        "",
        "Written by `benchmarks/bench_peer_panels.py` (see its docstring for exactly",
        "what is timed). Warm times, minimum of "
        f"{r['settings']['rounds']} alternating rounds; jaxplate's compile time "
        "(first call of a new mode count - warm) separately.",
        "",
        f"Machine: {r['machine']['platform']}, {r['machine']['cpus']} CPU cores shared "
        "with other jobs; load average at start "
        f"{r['machine']['load_average_at_start']}, at end "
        f"{r['machine'].get('load_average_at_end')}. Under such load absolute times "
        "vary by 2x or more between runs; compare the columns of one row.",
        f"Versions: {r['versions']}.",
        "Plate: aluminium h = 1 mm, M = 2, undamped piston theory, lambda = 2 q a^3/"
        "(beta D); panels with rotary inertia off, flow along x, simply supported "
        "(its defaults).",
        "",
        "| plate | target | jaxplate nx | lambda (error) | jit warm ms | jit compile s | "
        "host warm ms | host compile s | map ms | panels m x n (w dofs) | lambda (error) | "
        "eigen-solves | panels lean ms | panels freq() ms | lean / jit | freq / jit | "
        "lean / host | freq / host |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
        "---:|---:|",
    ]
    for x in r["rows"]:
        jp_part = (f"| {x['plate']} | {100 * x['target']:g} % | {x['jaxplate_nx']} | "
                   f"{x['jaxplate_lambda']:.3f} ({100 * x['jaxplate_error']:+.4f} %) | "
                   f"{1e3 * x['jaxplate_jit_warm_s']:.2f} | {x['jaxplate_jit_compile_s']:.1f} | "
                   f"{1e3 * x['jaxplate_warm_s']:.1f} | {x['jaxplate_compile_s']:.1f} | "
                   f"{1e3 * x['jaxplate_map_warm_s']:.0f} |")
        if "panels_m" in x:
            p_part = (f" {x['panels_m']} x {x['panels_n']} ({x['panels_size']}) | "
                      f"{x['panels_lambda']:.3f} ({100 * x['panels_error']:+.4f} %) | "
                      f"{x['panels_eigensolves']} | {1e3 * x['panels_warm_s']:.1f} | "
                      f"{1e3 * x['panels_idiomatic_warm_s']:.0f} | "
                      f"{x['ratio_lean_over_jit']:.0f} | {x['ratio_freq_over_jit']:.0f} | "
                      f"{x['ratio_lean_over_host']:.2f} | {x['ratio_freq_over_host']:.1f} |")
        else:
            p_part = " - |" * 9
        lines.append(jp_part + p_part)
    lines += [
        "",
        "jit: the whole solve (model + Newton) compiled by `equinox.filter_jit`, plate "
        "traced; host: the same calls outside a jit (`linear_model`'s compiled pieces, "
        "then `solve_critical_point`'s one program with the onset check); map: "
        "`critical_points(num=41)`. panels "
        "lean: its matrices, w block, dense `eigvals` per bisection step; panels "
        "freq(): its documented `structsolve.freq` on all 3 m n dofs. Ratios are "
        "panels time / jaxplate time (> 1: jaxplate faster). jaxplate's compile "
        "time is not in its warm time; panels has none. Host compile times are "
        "first call - warm within this process: a/b = 2 at nx = 9 reuses the "
        "square's nx = 9 compilation (same shapes), the first nx of the run pays "
        "the one-off compilation shared by all.",
    ]
    lines += [
        "", "Against the baseline and cold (map route `critical_points(num=41)`, warm "
        "in child processes; first result: a fresh process at nx + 1, a mode count "
        "not compiled before, imports included; panels at m + 1):", "",
        "| plate | target | map ms | map ms (baseline) | baseline / this | first result s "
        "(import s) | baseline first result s | panels first result s | "
        "first result / panels' |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for x in r["rows"]:
        if "this_first_result_s" not in x:
            continue
        base = x.get("baseline_map_warm_s", float("nan"))
        pfr = x.get("panels_first_result_s", float("nan"))
        lines.append(
            f"| {x['plate']} | {100 * x['target']:g} % | "
            f"{1e3 * x['jaxplate_map_warm_this_child_s']:.2f} | {1e3 * base:.1f} | "
            f"{base / x['jaxplate_map_warm_this_child_s']:.1f} | "
            f"{x['this_first_result_s']:.2f} ({x['this_import_s']:.2f}) | "
            f"{x.get('baseline_first_result_s', float('nan')):.2f} | {pfr:.2f} | "
            f"{x['this_first_result_s'] / pfr:.1f} |")
    if "first_result_water" in r:
        lines += ["", "First result, potential flow (seed plate in water, 3 x 3 modes, "
                  "fresh process): " + ", ".join(
                      f"{k} {v:.2f} s" for k, v in r["first_result_water"].items())
                  + f" (baseline: {r.get('baseline')})."]
    rows = [x for x in r["rows"] if "panels_m" in x]
    if rows:
        lines += ["", "Target (issue 11, item 5): at least 5x faster than panels at both "
                  "accuracies on both plates."]
        for route in ("jit", "host"):
            for base, what in (("lean", "panels lean"), ("freq", "panels freq()")):
                ratios = [x[f"ratio_{base}_over_{route}"] for x in rows]
                verdict = "met" if min(ratios) >= 5 else "MISSED"
                lines.append(f"- jaxplate {route} against {what}: {verdict} "
                             f"(ratios {min(ratios):.2g} to {max(ratios):.2g}).")
    lines += ["", "Convergence (lambda_cr against basis size):", ""]
    for name, c in r["convergence"].items():
        lines.append(f"- {name}, jaxplate (nx, 1): " + ", ".join(
            f"{k}: {v:.3f}" for k, v in c["jaxplate_nx"]))
        if "panels_m_n5" in c:
            lines.append(f"- {name}, panels (m, n = 5): " + ", ".join(
                f"{k[0]}: {v:.3f}" for k, v in c["panels_m_n5"])
                + f"; panels' limit (14 x 8): {c['panels_limit_m14_n8']:.3f}")
    if "panels_lean_in_jax_process_s" in r:
        lines += ["", "panels runs in a child process without JAX: `Shell()` calls "
                  "`gc.collect()`, whose cost grows with the objects alive in the process; "
                  "in this (JAX) process the square 0.1 % panels run took "
                  f"{1e3 * r['panels_lean_in_jax_process_s']:.0f} ms instead."]
    if "panels_error" in r:
        lines += ["", f"panels could not be run: {r['panels_error']}"]
    return "\n".join(lines) + "\n"


def cold_main():
    """`--cold`: only the first results, in fresh processes at a new mode count (the
    rows and bases of the last full record, `peer_panels.json`), this tree and the
    baseline alternating in each of `--repeats` rounds (minimum reported), beside
    panels' first lean and first documented-route (`structsolve.freq`) results.
    Writes `peer_panels_cold.json` and `.md`."""
    from _output import RESULTS, output_dir

    out = output_dir()
    repeats = int(sys.argv[sys.argv.index("--repeats") + 1]) if "--repeats" in sys.argv else 2
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    rows = json.loads((RESULTS / "peer_panels.json").read_text())["rows"]
    trees = {"this": here, "baseline": BASELINE}
    cases = [(r["plate"], r["target"], [r["a"], r["b"], r["jaxplate_nx"] + 1,
                                        PLATES[r["plate"]]["lam_hi"], "piston"],
              (r["a"], r["b"], r["panels_m"] + 1, r["panels_n"], r["target"])) for r in rows]
    cases.append(("seed, water (3 x 3)", None, [0, 0, 3, 0, "water"], None))
    loads = [os.getloadavg()[0]]
    best = {}
    for _ in range(repeats):
        for name, target, args, panels_args in cases:
            row = best.setdefault((name, target), {})
            for key, path in trees.items():
                t = float(child(FIRST_RESULT, args, path).split()[0])
                row[key] = min(row.get(key, math.inf), t)
            if panels_args is not None and PANELS is not None:
                for route in ("lean", "idiomatic"):
                    t = panels_first_result(*panels_args, route=route)
                    row[f"panels_{route}"] = min(row.get(f"panels_{route}", math.inf), t)
            loads.append(os.getloadavg()[0])
            print(name, target, row, f"(load {loads[-1]:.1f})", flush=True)
    report = {"machine": f"{platform.platform()}, {os.cpu_count()} CPUs",
              "baseline": BASELINE, "repeats": repeats, "load_average_1min": loads,
              "rows": [{"case": k[0], "target": k[1], **v} for k, v in best.items()]}
    (out / "peer_panels_cold.json").write_text(json.dumps(report, indent=2))
    lines = [
        "# First result at a new mode count, fresh process (jaxplate, baseline, panels)",
        "",
        f"{report['machine']}; `benchmarks/bench_peer_panels.py --cold`, minimum of "
        f"{repeats} rounds, this tree and the baseline ({BASELINE}) alternating; "
        f"1-minute load average during the runs {min(loads):.1f} to {max(loads):.1f}. "
        "Seconds from the process's start (imports included) to the first critical "
        "point of `critical_points(num=41)` at one mode more than the row's basis of "
        "`peer_panels.md` (piston theory, (nx + 1, 1) modes), or for the seed plate in "
        "water at 3 x 3 modes; panels at m + 1, its lean route and its documented "
        "route (`structsolve.freq`). Ratios: jaxplate / panels (> 1: panels first).",
        "",
        "| case | target | this s | baseline s | this / baseline | panels lean s "
        "| panels freq() s | this / panels lean | this / panels freq() |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in report["rows"]:
        lean, idiom = r.get("panels_lean", math.nan), r.get("panels_idiomatic", math.nan)
        target = "" if r["target"] is None else f"{100 * r['target']:g} %"
        lines.append(f"| {r['case']} | {target} | {r['this']:.2f} | {r['baseline']:.2f} | "
                     f"{r['this'] / r['baseline']:.2f} | {lean:.2f} | {idiom:.2f} | "
                     f"{r['this'] / lean:.1f} | {r['this'] / idiom:.1f} |")
    (out / "peer_panels_cold.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    if "--panels-worker" in sys.argv:
        _panels_worker()
    elif "--cold" in sys.argv:
        cold_main()
    else:
        main()
