"""Self-sustained vibrations of the supersonic square panel: nonlinear modes against
exact limit cycles, the exact branch against brute-force direct integration, and
the time per limit cycle against the number of modes.

Panel: aluminium 0.5 x 0.5 x 0.001 m, first-order piston theory at M = 2 with
aerodynamic damping (air density 0.54 kg/m^3: mass ratio 0.1), von Karman terms
with movable edges; the onset is a supercritical Hopf point.

1. Nonlinear modes. The exact branch (shooting, `limit_cycle`, continued in
   `lambda` from the Hopf point) from onset to `3 lambda_cr` (or as far as the
   continuation goes), against the parametrisation-method mode of orders 3, 5, 7
   (`hopf_manifold`, unfolded in `lambda`) and the seed's graph-style cubic mode
   built at each speed (`nonlinear_mode` + its reduced cycle). Error of the
   largest deflection; the validity range of each (largest `lambda / lambda_cr`
   with error below 1 %). The radius of convergence of the unfolding is
   estimated from the ratio test on the coefficients `R_(1,0,c)` of the critical
   eigenvalue's Taylor series in `lambda` (order 15, linear part only).
2. Branch against brute force. 20 speeds from just past onset to `1.5 lambda_cr`:
   the continued exact branch against settling a direct integration from a small
   perturbation at each speed (`settle`, peak change below 1e-4 per 20 periods),
   warm times (both compiled first), and the error of each against the exact
   amplitude.
3. Time per limit cycle (warm, a continuation step from the previous cycle, and
   the first cold solve) against the mode set.

Run: python benchmarks/bench_self_sustained.py [--record]   (about 10 minutes on 2 cores)
"""

import json
import sys
import time

import jax
import jax.numpy as jnp

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _output import output_dir  # noqa: E402

import jaxplate as jp  # noqa: E402
from jaxplate._analyses.hopf_manifold import parametrise_hopf  # noqa: E402
from jaxplate._analyses.nonlinear_mode import mode_limit_cycle  # noqa: E402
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


def part1(rom, lin, hopf):
    manifold = jp.hopf_manifold(rom, hopf, order=7)
    lam_c, vh = manifold.lambda_cr, float(hopf.speed)
    ratios = np.concatenate([1 + np.geomspace(1e-3, 0.1, 8), np.linspace(1.15, 3.0, 38)])
    cycles, _ = branch(rom, manifold, vh, lam_c, lam_c * ratios)
    rows = []
    for c in cycles:
        lam = float(lin.dynamic_pressure_parameter(c.speed))
        exact = float(c.max_deflection)
        row = {"lambda_ratio": lam / lam_c, "exact_max_deflection_m": exact,
               "stable": bool(c.stable)}
        for order in (3, 5, 7):
            pred = float(manifold.max_deflection(lam, order))
            row[f"order_{order}_error"] = pred / exact - 1 if np.isfinite(pred) else None
        rows.append(row)
    # The seed's graph-style cubic mode, built at each speed (a few near onset).
    seed_rows = []
    for c in cycles[:8]:
        lam = float(lin.dynamic_pressure_parameter(c.speed))
        mode = jp.nonlinear_mode(rom, c.speed)
        n = rom.size
        z0 = np.asarray(c.orbit.initial_state)
        k = mode.master
        guess_amp = float(np.max(np.abs(np.asarray(c.orbit.states)[:, k])))
        try:
            mc = mode_limit_cycle(mode, guess_amp)
            err = mc.max_deflection / float(c.max_deflection) - 1 \
                if result_name(mc.result) == "successful" else None
        except Exception:  # noqa: BLE001
            err = None
        del n, z0
        seed_rows.append({"lambda_ratio": lam / lam_c, "graph_cubic_error": err})

    # Radius of the unfolding: ratio test on the eigenvalue's Taylor coefficients.
    def jac(lam):
        return rom.first_order_matrix(vh * jnp.sqrt(lam / lam_c))

    par = parametrise_hopf(jac, lambda z: 0.0 * z**3, lam_c, 2 * rom.size, 15)
    coef = [abs(par["R"][(1, 0, c)]) for c in range(1, 8) if (1, 0, c) in par["R"]]
    radius = [coef[i] / coef[i + 1] / lam_c for i in range(len(coef) - 1)]
    ev = np.linalg.eigvals(np.asarray(jac(lam_c)))
    validity = {}
    for order in (3, 5, 7):
        ok = [r["lambda_ratio"] for r in rows
              if r[f"order_{order}_error"] is not None and abs(r[f"order_{order}_error"]) < 0.01]
        bad = [r["lambda_ratio"] for r in rows
               if r[f"order_{order}_error"] is None or abs(r[f"order_{order}_error"]) >= 0.01]
        first_bad = min(bad) if bad else None
        validity[order] = max([x for x in ok if first_bad is None or x < first_bad],
                              default=None)
    return {
        "lambda_cr": lam_c, "hopf_speed": vh, "K_m": float(jp.hopf_verdict(rom, hopf)
                                                           .amplitude_constant),
        "c1": [manifold.normal_form[(2, 1, 0)].real, manifold.normal_form[(2, 1, 0)].imag],
        "rows": rows, "seed_graph_mode": seed_rows, "validity_1pct": validity,
        "unfolding_radius_ratio_test": radius,
        "eigenvalues_at_hopf": sorted([[float(x.real), float(x.imag)] for x in ev
                                       if x.imag > 0]),
        "branch_top_lambda_ratio": rows[-1]["lambda_ratio"] if rows else None,
    }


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


def main():
    out = output_dir()
    lin, rom = model(2)
    hopf = hopf_point(lin)
    print("1. nonlinear modes against the exact branch")
    t = time.perf_counter()
    r1 = part1(rom, lin, hopf)
    r1["seconds"] = time.perf_counter() - t
    print(f"  validity (1 %): {r1['validity_1pct']}, radius of the unfolding "
          f"{r1['unfolding_radius_ratio_test'][-1]:.4f} lambda_cr")
    print("2. exact branch against brute-force direct integration")
    r2 = part2(rom, lin, hopf)
    for name, r in r2["rows"].items():
        print(f"  {name}: {r['seconds']:.2f} s, max error {r['error_max']:.1e}")
    print("3. time per limit cycle against the mode set")
    sets = [2, 3, 4]
    try:  # rectangular mode sets, where supported
        jp.build(jp.Design(plate=PLATE, fluid=AIR), (6, 1))
        sets = [(6, 1), (8, 1), (12, 1), (8, 2), (12, 3), 2, 3, 4]
    except (ValueError, TypeError):
        print("  (rectangular mode sets not available: square sets only)")
    r3 = part3(sets)
    result = {"machine": "2 CPU cores (shared)", "argv": sys.argv[1:],
              "nonlinear_modes": r1, "branch_vs_brute_force": r2, "time_per_cycle": r3}
    (out / "self_sustained.json").write_text(json.dumps(result, indent=2, default=str))
    lines = ["# Self-sustained vibrations: recorded results", "",
             "`benchmarks/bench_self_sustained.py` (module docstring for the method). "
             "Panel: aluminium 0.5 x 0.5 x 0.001 m, piston theory M = 2, mass ratio 0.1, "
             "2 x 2 modes unless stated.", "",
             f"Hopf point: lambda_cr = {r1['lambda_cr']:.6g} (V = {r1['hopf_speed']:.6g} m/s), "
             f"c1 = {r1['c1'][0]:.5f} {r1['c1'][1]:+.5f}i (supercritical), "
             f"K = {r1['K_m']:.5e} m.", "",
             "## 1. Nonlinear modes against the exact branch", "",
             "| lambda / lambda_cr | exact max|w| / h | stable | order 3 | order 5 | order 7 |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in r1["rows"]:
        def pct(x):
            return "n/a" if x is None else f"{100 * x:+.3g} %"
        lines.append(f"| {r['lambda_ratio']:.4f} | {r['exact_max_deflection_m'] / 1e-3:.4g} | "
                     f"{'yes' if r['stable'] else 'no'} | {pct(r['order_3_error'])} | "
                     f"{pct(r['order_5_error'])} | {pct(r['order_7_error'])} |")
    lines += ["", f"Validity (largest lambda / lambda_cr below 1 % error): "
              f"{r1['validity_1pct']}.", "",
              "Radius of convergence of the unfolding in lambda (ratio test on the "
              "critical eigenvalue's Taylor coefficients): "
              + ", ".join(f"{x:.4f}" for x in r1["unfolding_radius_ratio_test"])
              + " lambda_cr. Eigenvalues at the Hopf point (upper half): "
              + ", ".join(f"{a:+.4f}{b:+.4f}i" for a, b in r1["eigenvalues_at_hopf"]) + ".",
              "", "The seed's graph-style cubic mode built at each speed:", "",
              "| lambda / lambda_cr | error |", "| --- | --- |"]
    for r in r1["seed_graph_mode"]:
        e = r["graph_cubic_error"]
        err = "failed" if e is None else f"{100 * e:+.3g} %"
        lines.append(f"| {r['lambda_ratio']:.4f} | {err} |")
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
        lines.append(f"| {r['modes']} | {r['states']} | {r['lambda_cr']:.6g} | "
                     f"{r['first_cycle_s_cold']:.1f} | {1e3 * r['cycle_s_warm']:.1f} |")
    (out / "self_sustained.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / 'self_sustained.md'}")


if __name__ == "__main__":
    main()
