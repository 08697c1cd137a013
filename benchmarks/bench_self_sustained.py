"""Self-sustained vibrations of the supersonic square panel: nonlinear modes against
exact limit cycles, the exact branch against brute-force direct integration, and
the time per limit cycle against the number of modes.

Panel: aluminium 0.5 x 0.5 x 0.001 m, first-order piston theory at M = 2 with
aerodynamic damping (air density 0.54 kg/m^3: mass ratio 0.1), von Karman terms
with movable edges; the onset is a supercritical Hopf point.

1. Nonlinear modes. On the 2 x 2 and 4 x 4 panels, undamped and with modal
   structural damping 0.005: the exact branch (shooting, `limit_cycle`, continued
   in `lambda` from the Hopf point) from onset to `2 lambda_cr`, against the
   multi-pair manifold (`hopf_manifold`, masters chosen automatically: the
   critical pair, its coalescence partner and the pairs the cubic force reaches
   near 3 and 5 omega; graph style, cycles by collocation of the reduced
   dynamics) of orders 3, 5, 7, its error estimates (invariance
   residual along the predicted cycle over `|F|`, change from order 5), the
   multi-pair complex normal form of order 7 (`style="normal"`) and the one-pair
   one (`masters=[]`, the previous method); the seed's graph-style cubic mode
   built at each speed (2 x 2, undamped). Error of the largest deflection; the
   validity range of each (largest `lambda / lambda_cr` below 1 % error). Two
   ratio tests: the unfolding in `lambda` (linear part only, order 15: the
   one-pair critical eigenvalue's series and the two-pair block's), and the
   normal form's amplitude series (the largest reduced coefficient of each
   degree at `mu = 0`); where the frequency of each slave the force reaches,
   over the masters', crosses an odd harmonic (`crossings`).
2. Branch against brute force. 20 speeds from just past onset to `1.5 lambda_cr`:
   the continued exact branch against settling a direct integration from a small
   perturbation at each speed (`settle`, peak change below 1e-4 per 20 periods),
   warm times (both compiled first), and the error of each against the exact
   amplitude.
3. Time per limit cycle (warm, a continuation step from the previous cycle, and
   the first cold solve) against the mode set.

Run: python benchmarks/bench_self_sustained.py [--record] [--modes-only] [--modes=N]
(--modes-only: part 1 only, parts 2 and 3 and the cases not rerun kept from the
recorded JSON; --modes=N: the N x N panel only; --undamped: no structural damping;
--damped: only with it; --coarse: five lambda past 1.1 lambda_cr)
"""

import json
import os
import re
import sys
import time

import jax
import jax.numpy as jnp

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _output import RESULTS, output_dir  # noqa: E402

import jaxplate as jp  # noqa: E402
from jaxplate._analyses.hopf_manifold import parametrise_hopf  # noqa: E402
from jaxplate._analyses.periodic import settle  # noqa: E402
from jaxplate._solution import result_name  # noqa: E402

PLATE = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
AIR = jp.PistonTheory(mach=2.0, rho=0.54)


def model(modes):
    design = jp.Design(plate=PLATE, fluid=AIR)
    return jp.build(design, modes), jp.build(design, modes, nonlinear=True)


def hopf_point(lin):
    cps = jp.critical_points(lin, float(AIR.speed_for_lambda(PLATE, 900.0)), num=41)
    return [p for _, p in cps if p is not None and p.kind == "hopf"][0]


def branch(rom, manifold, vh, lam_c, lams):
    """Exact cycles at `lams` (ascending), by natural continuation; stops at the
    first failure. Returns (cycles, seconds per cycle)."""
    out, guess, times = [], manifold.cycle_guess(lams[0]), []
    for lam in lams:
        t = time.perf_counter()
        try:
            c = jp.limit_cycle(rom, float(vh * np.sqrt(lam / lam_c)), guess=guess)
        except Exception as e:  # noqa: BLE001 -- recorded, the branch stops
            print(f"  branch stops at lambda = {lam:.6g}: {str(e).splitlines()[0]}")
            break
        times.append(time.perf_counter() - t)
        if result_name(c.result) != "successful":
            print(f"  branch stops at lambda = {lam:.6g}: {result_name(c.result)}")
            break
        out.append(c)
        guess = c
    return out, times


def validity(rows, key):
    """Largest `lambda / lambda_cr` before the first error of 1 % or more."""
    bad = [r["lambda_ratio"] for r in rows if r[key] is None or abs(r[key]) >= 0.01]
    ok = [r["lambda_ratio"] for r in rows if r[key] is not None and abs(r[key]) < 0.01
          and (not bad or r["lambda_ratio"] < min(bad))]
    return max(ok, default=None)


def ratio_radius(coef):
    return [float(coef[i] / coef[i + 1]) for i in range(len(coef) - 1) if coef[i + 1] > 0]


def part1(modes, damping, seed_mode=False):
    design = jp.Design(plate=PLATE, fluid=AIR, damping_ratio=damping)
    lin, rom = jp.build(design, modes), jp.build(design, modes, nonlinear=True)
    hopf = hopf_point(lin)
    t = time.perf_counter()
    manifold = jp.hopf_manifold(rom, hopf, order=7)
    build_s = time.perf_counter() - t
    one = jp.hopf_manifold(rom, hopf, order=7, masters=[], style="normal")
    normal = jp.hopf_manifold(rom, hopf, order=7, style="normal")
    lam_c, vh = manifold.lambda_cr, float(hopf.speed)
    manifold.max_deflection(1.3 * lam_c)
    evals = []
    for f in np.linspace(1.31, 1.5, 20):  # warm: each a new lambda, solved from the last
        t = time.perf_counter()
        manifold.max_deflection(f * lam_c)
        evals.append(time.perf_counter() - t)
    eval_s, eval_median_s = float(min(evals)), float(np.median(evals))
    ratios = np.concatenate([1 + np.geomspace(1e-3, 0.1, 8), np.linspace(1.15, 2.0, 18)
                             if "--coarse" not in sys.argv else [1.15, 1.2, 1.3, 1.4, 1.5]])
    cycles, branch_times = branch(rom, manifold, vh, lam_c, lam_c * ratios)
    rows = []
    for c in cycles:
        lam = float(lin.dynamic_pressure_parameter(c.speed))
        exact = float(c.max_deflection)
        row = {"lambda_ratio": lam / lam_c, "exact_max_deflection_m": exact,
               "stable": bool(c.stable)}
        for name, m in (("", manifold), ("normal_", normal), ("one_pair_", one)):
            for order in (3, 5, 7):
                pred = float(m.max_deflection(lam, order))
                row[f"{name}order_{order}_error"] = (pred / exact - 1 if np.isfinite(pred)
                                                     else None)
        est = manifold.error_estimate(lam, 7)
        row["order_7_residual"], row["order_7_change"] = (float(est["residual"]),
                                                          float(est["change"]))
        rows.append(row)
    # The seed's graph-style mode of orders 3, 5, 7, built again at each speed.
    seed_rows = seed_mode_part(rom, cycles[:10], lam_c) if seed_mode else None
    # Radii: the unfolding (linear part, order 15) and the amplitude series.
    def jac(lam):
        return rom.first_order_matrix(vh * jnp.sqrt(lam / lam_c))

    radii = {}
    for name, ms in (("one_pair", []), ("multi_pair", None)):
        par = parametrise_hopf(jac, lambda z: 0.0 * z**3, lam_c, 2 * rom.size, 15, masters=ms)
        r = len(par["eigenvalues"])
        coef = []
        for c in range(1, 8):
            block = [par["R"][k][:r] for k in par["R"]
                     if k[-1] == c and sum(k[:r]) == 1 and sum(k[r:-1]) == 0]
            coef.append(max((np.abs(b).max() for b in block), default=0.0))
        radii[f"unfolding_{name}"] = [x / lam_c for x in ratio_radius(coef)]
    nf = normal.normal_form
    amp = [max(np.abs(v).max() for k, v in nf.items() if k[-1] == 0 and sum(k[:-1]) == d)
           for d in (3, 5, 7)]
    radii["amplitude_multi_pair"] = [float(np.sqrt(x)) for x in ratio_radius(amp)]
    top = {f"{m}": float(manifold.amplitude(m * lam_c)) for m in (1.1, 1.5, 2.0)}
    radii["crossings"] = crossings(rom, vh, lam_c, manifold)
    out = {"modes": modes, "damping_ratio": damping, "states": 2 * rom.size,
           "lambda_cr": lam_c, "hopf_speed": vh,
           "masters": [[float(x.real), float(x.imag)] for x in manifold.eigenvalues],
           "build_s_order_7": build_s, "evaluate_s": eval_s,
           "evaluate_median_s": eval_median_s,
           "branch_step_median_s": float(np.median(branch_times[1:])) if branch_times else None,
           "rows": rows,
           "seed_graph_mode": seed_rows, "radii": radii, "master_amplitude": top,
           "branch_top_lambda_ratio": rows[-1]["lambda_ratio"] if rows else None}
    out["validity_1pct"] = {k: validity(rows, k) for k in (
        "order_3_error", "order_5_error", "order_7_error", "normal_order_7_error",
        "one_pair_order_7_error")}
    print(f"  modes {modes}, damping {damping}: masters {out['masters']}, build "
          f"{build_s:.1f} s, validity {out['validity_1pct']}", flush=True)
    return out


def crossings(rom, vh, lam_c, manifold, ks=(1, 3, 5, 7)):
    """The slave pairs the cubic force reaches from the masters (as
    `master_eigenvalues` tests a harmonic pair) and where their frequency over the
    masters' (linear, on 41 lambda to 2 lambda_cr) crosses an odd harmonic `k`: there
    the cycle's `k`-th harmonic is resonant with a slave (more so with the hardening),
    which bounds the series. `[(frequency / omega at the onset, k, lambda / lambda_cr)]`."""
    a0 = np.asarray(rom.first_order_matrix(vh))
    lam, vec = np.linalg.eig(a0)
    left = np.linalg.inv(vec)
    rng = np.random.default_rng(0)
    x = np.real(vec[:, [int(np.argmin(np.abs(lam - s))) for s in manifold.eigenvalues]]
                @ (rng.standard_normal(manifold.pairs) + 1j * rng.standard_normal(manifold.pairs)))
    fx = np.concatenate([np.zeros(rom.size), -np.asarray(rom.mass_inv) @ np.asarray(
        rom.nonlinear_force(jnp.asarray(x[:rom.size])))])
    om = manifold.omega
    slaves = [s for i, s in enumerate(lam) if s.imag > 0
              and np.min(np.abs(manifold.eigenvalues - s)) > 1e-6
              and abs(left[i] @ fx) > 1e-8 * np.linalg.norm(left[i]) * np.linalg.norm(fx)]
    grid = np.linspace(1.0, 2.0, 41)
    ratios = []
    for f in grid:  # each slave's frequency over the masters', tracked by nearest
        ev = np.linalg.eigvals(np.asarray(rom.first_order_matrix(vh * np.sqrt(f))))
        ev = np.sort(ev[ev.imag > 0].imag)
        prev = ratios[-1][1] if ratios else [s.imag for s in slaves]
        now = [ev[np.argmin(np.abs(ev - p))] for p in prev]
        ratios.append((ev[0], now))
    out = []
    for j, s in enumerate(slaves):
        r = np.array([now[j] / w for w, now in ratios])
        for k in ks:
            hit = np.flatnonzero(np.diff(np.sign(r - k)) != 0)
            if hit.size:
                i = hit[0]
                out.append((float(s.imag / om), k, float(grid[i] + (grid[i + 1] - grid[i])
                                                        * (k - r[i]) / (r[i + 1] - r[i]))))
    return out


def part2(rom, lin, hopf):
    """The exact branch (default and loose tolerances) against settling direct
    integrations (two settling tolerances); errors against the default branch."""
    from jaxplate._analyses.equilibria import max_deflection

    manifold = jp.hopf_manifold(rom, hopf, order=3)
    lam_c, vh = manifold.lambda_cr, float(hopf.speed)
    lams = lam_c * (1 + 0.5 * (np.arange(1, 21) / 20) ** 2)
    loose = {"rtol": 1e-7, "atol": 1e-9, "newton_rtol": 1e-6, "newton_atol": 1e-8}
    rows = {}
    for name, kw in (("branch", {}), ("branch_loose", loose)):
        def run(ls, kw=kw):
            out, guess = [], manifold.cycle_guess(ls[0])
            for lam in ls:
                c = jp.limit_cycle(rom, float(vh * np.sqrt(lam / lam_c)), guess=guess, **kw)
                out.append(c)
                guess = c
            return out
        run(lams[:2])  # compile
        t = time.perf_counter()
        cycles = run(lams)
        rows[name] = {"seconds": time.perf_counter() - t,
                      "amplitude": np.array([float(c.max_deflection) for c in cycles]),
                      "ok": all(result_name(c.result) == "successful" for c in cycles)}
        if name == "branch":
            ref = cycles
    exact = rows["branch"]["amplitude"]
    h, ns = float(rom.length), rom.linear.modes
    for tol in (1e-4, 1e-6):
        settle(rom, ref[0].speed, tol=tol)  # compile
        t = time.perf_counter()
        amp, sim = [], 0.0
        for c in ref:
            zs, _, elapsed, _ = settle(rom, c.speed, tol=tol)
            amp.append(float(max_deflection(zs[:, :rom.size] * h, ns).max()))
            sim += elapsed
        rows[f"brute_force_tol_{tol:g}"] = {"seconds": time.perf_counter() - t,
                                            "amplitude": np.array(amp),
                                            "simulated_s": sim, "ok": True}
    table = {}
    for name, r in rows.items():
        err = np.abs(r["amplitude"] / exact - 1)
        table[name] = {"seconds": r["seconds"], "error_max": float(err.max()),
                       "error_median": float(np.median(err)), "all_successful": r["ok"],
                       "simulated_s": r.get("simulated_s")}
    return {"speeds": len(ref), "rows": table,
            "branch_trivial_multiplier_error_max": float(max(
                float(c.orbit.trivial_multiplier_error) for c in ref))}


def part3(mode_sets):
    rows = []
    for modes in mode_sets:
        lin, rom = model(modes)
        hopf = hopf_point(lin)
        manifold = jp.hopf_manifold(rom, hopf, order=3)
        lam_c, vh = manifold.lambda_cr, float(hopf.speed)
        t = time.perf_counter()
        c0 = jp.limit_cycle(rom, float(vh * np.sqrt(1.02)), guess=manifold.cycle_guess(
            1.02 * lam_c))
        cold = time.perf_counter() - t
        warm = []
        guess = c0
        for f in (1.03, 1.04, 1.05):
            t = time.perf_counter()
            c = jp.limit_cycle(rom, float(vh * np.sqrt(f)), guess=guess)
            jax.block_until_ready(c.period)
            warm.append(time.perf_counter() - t)
            guess = c
        rows.append({"modes": modes, "states": 2 * rom.size, "lambda_cr": lam_c,
                     "first_cycle_s_cold": cold, "cycle_s_warm": float(min(warm)),
                     "result": result_name(c.result),
                     "max_deflection_at_1.05_m": float(c.max_deflection)})
        print(f"  modes {modes}: lambda_cr {lam_c:.6g}, cold {cold:.1f} s, warm "
              f"{min(warm) * 1e3:.1f} ms")
    return rows


CASES = ((2, None), (2, 0.005), (4, None), (4, 0.005))


def pct(x):
    return "n/a" if x is None else f"{100 * x:+.3g} %"


def part1_lines(case):
    head = (f"### {case['modes']} x {case['modes']} modes, "
            + ("undamped structure" if case["damping_ratio"] is None
               else f"modal damping {case['damping_ratio']}"))
    lines = [head, "",
             f"Hopf point lambda_cr = {case['lambda_cr']:.6g} (V = {case['hopf_speed']:.6g} "
             "m/s); masters (automatic, nondimensional): "
             + ", ".join(f"{a:+.4f}{b:+.4f}i" for a, b in case["masters"])
             + f". Build (order 7): {case['build_s_order_7']:.1f} s; one prediction "
             f"(max|w| at a new lambda, warm): {1e3 * case['evaluate_s']:.2f} ms"
             + ("" if "evaluate_median_s" not in case else
                f" least of 20, {1e3 * case['evaluate_median_s']:.2f} ms median; one exact "
                f"cycle (a continuation step, warm, median): "
                f"{1e3 * case['branch_step_median_s']:.0f} ms: ratio "
                f"{case['branch_step_median_s'] / case['evaluate_median_s']:.0f} (medians; "
                "equal 1 % accuracy where the table shows order 7 within 1 %)") + ".", "",
             "| lambda / lambda_cr | exact max|w| / h | stable | order 3 | order 5 | order 7 "
             "| residual (7) | change (7) | normal form, order 7 | one pair, order 7 |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in case["rows"]:
        lines.append(f"| {r['lambda_ratio']:.4f} | {r['exact_max_deflection_m'] / 1e-3:.4g} | "
                     f"{'yes' if r['stable'] else 'no'} | {pct(r['order_3_error'])} | "
                     f"{pct(r['order_5_error'])} | {pct(r['order_7_error'])} | "
                     f"{r['order_7_residual']:.1e} | {pct(r['order_7_change'])} | "
                     f"{pct(r['normal_order_7_error'])} | {pct(r['one_pair_order_7_error'])} |")
    v = case["validity_1pct"]
    rad = case["radii"]
    lines += ["", "Validity (largest lambda / lambda_cr below 1 % error): multi-pair graph "
              f"order 3 {v['order_3_error']}, order 5 {v['order_5_error']}, order 7 "
              f"{v['order_7_error']}; multi-pair normal form, order 7 "
              f"{v['normal_order_7_error']}; one pair, order 7 "
              f"{v['one_pair_order_7_error']}.", "",
              "Ratio tests: unfolding in lambda (lambda_cr units), one pair "
              + ", ".join(f"{x:.4f}" for x in rad["unfolding_one_pair"]) + "; multi-pair block "
              + ", ".join(f"{x:.3g}" for x in rad["unfolding_multi_pair"])
              + ". Amplitude series (|a| units, degrees 3/5 and 5/7): "
              + ", ".join(f"{x:.3g}" for x in rad["amplitude_multi_pair"])
              + "; the cycle's |a| at 1.1, 1.5, 2 lambda_cr: "
              + ", ".join(f"{x:.3g}" for x in case["master_amplitude"].values()) + "."]
    if "crossings" in rad:
        lines += ["Slave pairs the cubic force reaches from the masters, and where their "
                  "frequency over the masters' (linear) crosses an odd harmonic k (the "
                  "cycle's k-th harmonic resonant; earlier with the hardening): "
                  + (", ".join(f"{w:.3f} omega: k = {k} at {at:.3f} lambda_cr"
                               for w, k, at in rad["crossings"]) or "none") + "."]
    lines += [""]
    if case.get("seed_graph_mode"):
        lines += seed_mode_lines(case["seed_graph_mode"])
    return lines


def build_6x1():
    """The build at (6, 1) modes, order 7: the first in the process (after the Hopf
    point: its programs compiled) and a second (compiled)."""
    lin, rom = model((6, 1))
    hopf = hopf_point(lin)
    out = {}
    for name in ("first", "second"):
        t = time.perf_counter()
        big = jp.hopf_manifold(rom, hopf, order=7)
        out[f"seconds_{name}"] = time.perf_counter() - t
    out.update(pairs=big.pairs, terms=int(big.exponents.shape[0]))
    print(f"  build at (6, 1) modes, order 7: {out['seconds_first']:.1f} s first, "
          f"{out['seconds_second']:.1f} s second", flush=True)
    return out


def main():
    out = output_dir()
    modes_only = "--modes-only" in sys.argv
    print("1. nonlinear modes against the exact branch")
    t0 = time.perf_counter()
    only = [int(a.split("=")[1]) for a in sys.argv if a.startswith("--modes=")]
    cases = [c for c in CASES if (not only or c[0] in only)
             and (c[1] is None or "--undamped" not in sys.argv)
             and (c[1] is not None or "--damped" not in sys.argv)]
    r1 = {"cases": [], "build_6x1": build_6x1()}
    if modes_only:  # parts 2 and 3, and the cases not rerun, as recorded; written per case
        old = json.loads((RESULTS / "self_sustained.json").read_text())
        r2, r3 = old["branch_vs_brute_force"], old["time_per_cycle"]
        kept = [c for c in old["nonlinear_modes"].get("cases", [])
                if (c["modes"], c["damping_ratio"]) not in set(cases)]
    for m, d in cases:
        r1["cases"].append(part1(m, d, seed_mode=(m, d) == (2, None)))
        r1["seconds"] = time.perf_counter() - t0
        if modes_only:
            write(out, dict(r1, cases=sorted(kept + r1["cases"], key=lambda c: (
                c["modes"], c["damping_ratio"] or 0.0))), r2, r3)
    if not modes_only:
        lin, rom = model(2)
        hopf = hopf_point(lin)
        print("2. exact branch against brute-force direct integration")
        r2 = part2(rom, lin, hopf)
        for name, r in r2["rows"].items():
            print(f"  {name}: {r['seconds']:.2f} s, max error {r['error_max']:.1e}")
        print("3. time per limit cycle against the mode set")
        r3 = part3([(6, 1), (8, 1), (12, 1), (8, 2), (12, 3), 2, 3, 4])
        write(out, r1, r2, r3)


def write(out, r1, r2, r3):
    result = {"machine": "2 CPU cores (shared)", "argv": sys.argv[1:],
              "load_average": os.getloadavg(),
              "nonlinear_modes": r1, "branch_vs_brute_force": r2, "time_per_cycle": r3}
    (out / "self_sustained.json").write_text(json.dumps(result, indent=2, default=str))
    lines = ["# Self-sustained vibrations: recorded results", "",
             "`benchmarks/bench_self_sustained.py` (module docstring for the method). "
             "Panel: aluminium 0.5 x 0.5 x 0.001 m, piston theory M = 2, mass ratio 0.1, "
             "2 x 2 modes unless stated. Machine: 2 shared CPU cores, load average "
             + ", ".join(f"{x:.1f}" for x in result["load_average"]) + " (1, 5, 15 min) at the "
             "end of the run.", "",
             "## 1. Nonlinear modes against the exact branch", "",
             "Errors of the largest deflection against the exact cycle; `residual (7)`: "
             "the invariance residual along the predicted cycle over |F| (order 7), "
             "`change (7)`: order 7 against order 5 (all three: the multi-pair manifold, "
             "graph style, the default). Then the multi-pair complex normal form (the cycle "
             "a relative equilibrium) and the normal form over the critical pair alone "
             "(the previous method).", ""]
    for case in r1["cases"]:
        lines += part1_lines(case)
    if "build_6x1" in r1:
        b = r1["build_6x1"]
        lines += [f"Build at (6, 1) modes, order 7 ({b['pairs']} pairs, {b['terms']} terms of "
                  f"W): {b['seconds_first']:.1f} s the first in the process (compiling its "
                  f"programs), {b['seconds_second']:.1f} s a second.", ""]
    lines += ["", "## 2. Exact branch against brute-force direct integration", "",
              f"{r2['speeds']} speeds from onset to 1.5 lambda_cr, warm (compiled). Error: "
              "largest deflection against the default branch (whose trivial Floquet "
              f"multiplier is 1 within {r2['branch_trivial_multiplier_error_max']:.1e}); "
              "brute force: settle from a small perturbation until the peak changes by "
              "less than `tol` per 20 periods (40 samples per period).", "",
              "| route | time [s] | max error | median error | motion simulated [s] |",
              "| --- | --- | --- | --- | --- |"]
    for name, r in r2["rows"].items():
        sim = "" if r["simulated_s"] is None else f"{r['simulated_s']:.1f}"
        lines.append(f"| {name} | {r['seconds']:.3f} | {r['error_max']:.1e} | "
                     f"{r['error_median']:.1e} | {sim} |")
    lines += ["",
              "## 3. Time per limit cycle against the mode set", "",
              "| modes | states | lambda_cr | first cycle, cold [s] | step, warm [ms] |",
              "| --- | --- | --- | --- | --- |"]
    for r in r3:
        modes = tuple(r["modes"]) if isinstance(r["modes"], list) else r["modes"]  # JSON
        lines.append(f"| {modes} | {r['states']} | {r['lambda_cr']:.6g} | "
                     f"{r['first_cycle_s_cold']:.1f} | {1e3 * r['cycle_s_warm']:.1f} |")
    path = out / "self_sustained.md"
    text = "\n".join(lines) + "\n"
    path.write_text(keep_other_sections(path.read_text() if path.exists() else "", text))
    print(f"wrote {path}")


def _blocks(text):
    """`[(heading, block)]`: the text split before each `##`/`###` heading line."""
    parts = re.split(r"(?m)^(?=###? )", text)
    return [(b.splitlines()[0] if b.startswith("#") else "", b) for b in parts]


def keep_other_sections(old: str, new: str) -> str:
    """`new` with the sections of `old` whose heading `new` lacks (a hand-written
    diagnosis, the gradients `bench_manifold_gradients.py` records), each put back
    after the section it followed in `old` (at the end when that one is gone)."""
    out, have = _blocks(new), {h for h, _ in _blocks(new)}
    prev = ""
    for head, block in _blocks(old):
        if head and head not in have:
            at = next((i + 1 for i, (h, _) in enumerate(out) if h == prev), len(out))
            out.insert(at, (head, block.rstrip("\n") + "\n\n"))
            have.add(head)
        prev = head
    return "".join(b for _, b in out).rstrip("\n") + "\n"


def seed_mode_part(rom, cycles, lam_c, orders=(3, 5, 7)):
    """The seed's graph-style mode (`nonlinear_mode`, built again at each speed) of
    each order against the exact `cycles` (ascending): errors of max|w| and each
    order's validity range (largest lambda / lambda_cr below 1 % error). Call from
    `part1` with its `cycles`; `seed_mode_lines` prints it."""
    lin = rom.linear
    lams = np.array([float(lin.dynamic_pressure_parameter(c.speed)) for c in cycles])
    mode = jp.nonlinear_mode(rom, cycles[0].speed, order=max(orders))
    rows = [{"lambda_ratio": lam / lam_c} for lam in lams]
    for order in orders:
        t = time.perf_counter()
        pred = mode.max_deflection(lams, order)
        est = mode.error_estimate(lams[:8], order)
        for i, (r, c) in enumerate(zip(rows, cycles)):
            r[f"seed_order_{order}_error"] = (float(pred[i]) / float(c.max_deflection) - 1
                                              if np.isfinite(pred[i]) else None)
            if i < 8:
                r[f"seed_order_{order}_residual"] = float(est["residual"][i])
        print(f"  seed mode order {order}: {time.perf_counter() - t:.1f} s", flush=True)
    return {"rows": rows, "validity_1pct": {o: validity(rows, f"seed_order_{o}_error")
                                            for o in orders}}


def seed_mode_lines(seed, orders=(3, 5, 7)):
    """Markdown lines of `seed_mode_part`'s result."""
    lines = ["The seed's graph-style mode (`nonlinear_mode`) built at each speed, orders "
             + ", ".join(map(str, orders)) + " (residual: along its cycle, over |F|):", "",
             "| lambda / lambda_cr | " + " | ".join(f"order {o} | residual ({o})"
                                                    for o in orders) + " |",
             "| --- |" + " --- | --- |" * len(orders)]
    for r in seed["rows"]:
        cells = []
        for o in orders:
            e, res = r[f"seed_order_{o}_error"], r.get(f"seed_order_{o}_residual")
            cells += ["failed" if e is None else pct(e),
                      "" if res is None or not np.isfinite(res) else f"{res:.1e}"]
        lines.append(f"| {r['lambda_ratio']:.4f} | " + " | ".join(cells) + " |")
    v = seed["validity_1pct"]
    lines += ["", "Validity of the seed's mode (largest lambda / lambda_cr below 1 % error): "
              + ", ".join(f"order {o} {v.get(o, v.get(str(o)))}" for o in orders) + ".", ""]
    return lines


if __name__ == "__main__":
    main()
