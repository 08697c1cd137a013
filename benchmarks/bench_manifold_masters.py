"""Which master pairs the 4 x 4 panel's nonlinear mode needs: the multi-pair
manifold over growing master sets against the exact branch.

Panel: the 4 x 4 case of `bench_self_sustained.py` (aluminium 0.5 x 0.5 x 0.001 m,
piston theory at M = 2, mass ratio 0.1, undamped). The exact branch is
`bench_self_sustained.branch` (`limit_cycle` continued from the automatic
manifold's guess) at the same `lambda` samples. Each master set is the automatic
one (`master_eigenvalues`: the critical pair, its coalescence partner, the
third-harmonic pair the force reaches) plus the slave pairs the cubic force reaches
whose onset frequency over `omega` is nearest the listed ratios; each is built by
`hopf_manifold(..., masters=...)` (graph style) at order 5 (order 7 with the
automatic set only: at five pairs the order-7 build asks for 53 GB), and its cycles'
largest deflection is compared with the exact one at every sample. Also, for the
sets at 1.2 and 1.35 `lambda_cr`: the graph evaluated
at the exact cycle's master coordinates against the exact slave coordinates (the
largest error over the cycle, per slave pair, in eigen-coordinates), which names
the slave that limits the series. The same at 1.1, 1.5 and 2 `lambda_cr` on the
2 x 2 panel with its automatic masters.

Run: python benchmarks/bench_manifold_masters.py [--record]
"""

import json
import os
import platform
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy: the record says one

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _output import output_dir  # noqa: E402
from bench_self_sustained import branch, hopf_point, model  # noqa: E402

import jaxplate as jp  # noqa: E402
from jaxplate._analyses.hopf_manifold import _monomials, degrees  # noqa: E402

# Added slave pairs, by onset frequency over omega (the nearest reachable pair).
# The last: every pair the force reaches (the manifold is then their whole subspace).
SETS = {"automatic": (), "+2.29, 2.34": (2.29, 2.34), "+2.29, 2.34, 5.74": (2.29, 2.34, 5.74),
        "+2.29, 2.34, 3.87, 4.15, 5.74": (2.29, 2.34, 3.87, 4.15, 5.74)}
RATIOS = np.concatenate([1 + np.geomspace(1e-3, 0.1, 8), np.linspace(1.15, 2.0, 18)])
PROBE = (1.2, 1.35)


def reachable_slaves(rom, vh, manifold):
    """`(eigenvalues, eigenvectors)` of the first-order matrix at the Hopf speed and
    the indices of the upper-half-plane slaves the cubic force reaches from the
    automatic masters (as `master_eigenvalues` tests a pair)."""
    a0 = np.asarray(rom.first_order_matrix(vh))
    lam, vec = np.linalg.eig(a0)
    left = np.linalg.inv(vec)
    rng = np.random.default_rng(0)
    idx = [int(np.argmin(np.abs(lam - s))) for s in manifold.eigenvalues]
    x = np.real(vec[:, idx] @ (rng.standard_normal(len(idx)) + 1j * rng.standard_normal(len(idx))))
    fx = np.concatenate([np.zeros(rom.size), -np.asarray(rom.mass_inv) @ np.asarray(
        rom.nonlinear_force(jax.numpy.asarray(x[:rom.size])))])
    slaves = [i for i in range(lam.size) if lam[i].imag > 0 and i not in idx
              and abs(left[i] @ fx) > 1e-8 * np.linalg.norm(left[i]) * np.linalg.norm(fx)]
    return lam, vec, slaves


def graph_errors(manifold, cycle, lam, vec, order):
    """The largest error over `cycle` of the graph (to `order`) at the exact master
    coordinates, relative to the largest state, and per slave pair `{frequency /
    omega: (error, exact size)}` in eigen-coordinates."""
    r, ex, cf = manifold.pairs, manifold.exponents, manifold.coefficients
    one = [int(np.flatnonzero((ex[:, :-1] == np.eye(2 * r, dtype=int)[j]).all(1)
                              & (ex[:, -1] == 0))[0]) for j in range(2 * r)]
    masters = np.concatenate([manifold.eigenvalues, np.conj(manifold.eigenvalues)])
    sl = [i for i in range(lam.size) if np.min(np.abs(lam[i] - masters)) > 1e-6]
    basis = np.linalg.inv(np.concatenate([cf[one].T, vec[:, sl]], axis=1))
    zs = np.asarray(cycle.orbit.states)
    c = zs @ basis.T
    keep = degrees(ex) <= order
    mu = float(cycle_lambda(manifold, cycle)) - manifold.lambda_cr
    zp = np.real(_monomials(c[:, :2 * r], ex[keep], mu) @ cf[keep])
    ce = (zp - zs) @ basis.T
    per = {round(float(lam[i].imag / manifold.omega), 3): (
        float(np.abs(ce[:, 2 * r + j]).max()), float(np.abs(c[:, 2 * r + j]).max()))
        for j, i in enumerate(sl) if lam[i].imag > 0 and np.abs(c[:, 2 * r + j]).max() > 1e-4}
    return float(np.abs(zp - zs).max() / np.abs(zs).max()), per


def cycle_lambda(manifold, cycle):
    return manifold.lambda_cr * (float(cycle.speed) / manifold.speed) ** 2


def main():
    out = output_dir()
    lin, rom = model(4)
    hopf = hopf_point(lin)
    auto = jp.hopf_manifold(rom, hopf, order=7)
    vh, lam_c = float(hopf.speed), auto.lambda_cr
    lam, vec, slaves = reachable_slaves(rom, vh, auto)
    cycles, _ = branch(rom, auto, vh, lam_c, lam_c * RATIOS)
    probes = {}
    for f in PROBE:
        z, period = auto.cycle_guess(f * lam_c)
        probes[f] = jp.limit_cycle(rom, float(vh * np.sqrt(f)), guess=(z, period))
    record = {"machine": f"{platform.platform()}, {os.cpu_count()} CPU cores",
              "load_average_start": list(os.getloadavg()), "lambda_cr": lam_c, "omega": auto.omega,
              "reachable_slaves_over_omega": [float(lam[i].imag / auto.omega) for i in slaves],
              "exact": [{"lambda_ratio": cycle_lambda(auto, c) / lam_c,
                         "max_deflection_m": float(c.max_deflection), "stable": bool(c.stable)}
                        for c in cycles], "sets": {}}
    for name, ratios in SETS.items():
        added = [complex(lam[min(slaves, key=lambda i: abs(lam[i].imag / auto.omega - q))])
                 for q in ratios]
        orders = (3, 5, 7) if not ratios else (3, 5)
        t = time.perf_counter()
        m = auto if not ratios else jp.hopf_manifold(
            rom, hopf, order=5, masters=[complex(s) for s in auto.eigenvalues[1:]] + added)
        build = time.perf_counter() - t if ratios else None
        errors = {o: [float(m.max_deflection(cycle_lambda(auto, c), o)) / float(c.max_deflection)
                      - 1 for c in cycles] for o in orders}
        entry = {"pairs": m.pairs, "masters_over_omega": [float(s.imag / auto.omega)
                                                          for s in m.eigenvalues],
                 "build_s": build, "errors": {str(o): e for o, e in errors.items()},
                 "validity_1pct": {str(o): validity(e) for o, e in errors.items()}}
        entry["graph_at_exact"] = {
            str(f): {str(o): graph_errors(m, probes[f], lam, vec, o) for o in orders}
            for f in PROBE}
        record["sets"][name] = entry
        print(name, entry["pairs"], "pairs, build", build, "validity", entry["validity_1pct"],
              flush=True)
    # The 2 x 2 panel alike: its automatic masters against its exact cycles.
    lin2, rom2 = model(2)
    hopf2 = hopf_point(lin2)
    auto2 = jp.hopf_manifold(rom2, hopf2, order=7)
    lam2, vec2, slaves2 = reachable_slaves(rom2, float(hopf2.speed), auto2)
    record["two_by_two"] = {"pairs": auto2.pairs, "reachable_slaves": len(slaves2),
                            "graph_at_exact": {}}
    for f in (1.1, 1.5, 2.0):
        z, period = auto2.cycle_guess(f * auto2.lambda_cr)
        c = jp.limit_cycle(rom2, float(hopf2.speed * np.sqrt(f)), guess=(z, period))
        record["two_by_two"]["graph_at_exact"][str(f)] = graph_errors(auto2, c, lam2, vec2, 7)[0]
    record["load_average_end"] = list(os.getloadavg())
    (out / "manifold_masters.json").write_text(json.dumps(record, indent=1))
    (out / "manifold_masters.md").write_text(report(record))
    print((out / "manifold_masters.md").read_text())


def validity(errors):
    """Largest `lambda / lambda_cr` before the first error of 1 % or more."""
    ok = [r for r, e in zip(RATIOS, errors) if np.isfinite(e) and abs(e) < 0.01]
    bad = [r for r, e in zip(RATIOS, errors) if not (np.isfinite(e) and abs(e) < 0.01)]
    ok = [r for r in ok if not bad or r < min(bad)]
    return float(max(ok)) if ok else None


def pct(e):
    return "n/a" if not np.isfinite(e) else f"{100 * e:+.3g} %"


def report(rec):
    sets = rec["sets"]
    cols = [(n, o) for n, s in sets.items() for o in s["errors"]]
    lines = ["# The 4 x 4 panel's nonlinear mode against its master pairs", "",
             "`benchmarks/bench_manifold_masters.py` (module docstring for the method). "
             f"Machine: {rec['machine']}, load average (1, 5, 15 min) "
             f"{', '.join(f'{x:.2f}' for x in rec['load_average_start'])} at the start, "
             f"{', '.join(f'{x:.2f}' for x in rec['load_average_end'])} at the end; one BLAS "
             "thread. "
             f"Hopf point lambda_cr = {rec['lambda_cr']:.6g}, omega = {rec['omega']:.5g} "
             "(nondimensional). Slave pairs the cubic force reaches from the automatic "
             "masters, onset frequency over omega: "
             + ", ".join(f"{q:.3f}" for q in sorted(rec["reachable_slaves_over_omega"])) + ".",
             "", "| master set | pairs (frequency / omega) | build order 5 [s] | "
             + " | ".join(f"valid to, order {o}" for o in (3, 5, 7)) + " |",
             "| --- | --- | --- | --- | --- | --- |"]
    for n, s in sets.items():
        v = s["validity_1pct"]
        freqs = ", ".join(f"{q:.3f}" for q in s["masters_over_omega"])
        build = "-" if s["build_s"] is None else f"{s['build_s']:.1f}"
        lines.append(f"| {n} | {s['pairs']} ({freqs}) | {build} | "
                     + " | ".join("-" if str(o) not in v else (
                         "none" if v[str(o)] is None else f"{v[str(o)]:.3f}") for o in (3, 5, 7))
                     + " |")
    lines += ["", "Errors of the largest deflection against the exact cycle:", "",
              "| lambda / lambda_cr | exact max|w| [mm] | " + " | ".join(
                  f"{n}, order {o}" for n, o in cols) + " |",
              "| --- | --- | " + " | ".join("---" for _ in cols) + " |"]
    for k, row in enumerate(rec["exact"]):
        lines.append(f"| {row['lambda_ratio']:.4f} | {1e3 * row['max_deflection_m']:.4g} | "
                     + " | ".join(pct(sets[n]["errors"][o][k]) for n, o in cols) + " |")
    lines += ["", "The graph at the exact cycle's master coordinates (largest error over the "
              "cycle over the largest state; per slave pair, frequency / omega: error / exact "
              "size, eigen-coordinates):", ""]
    for n, s in sets.items():
        for f, by_order in s.get("graph_at_exact", {}).items():
            for o, (total, per) in by_order.items():
                lines.append(f"- {n}, {f} lambda_cr, order {o}: {total:.2e}; " + ", ".join(
                    f"{q}: {e:.1e} / {x:.1e}" for q, (e, x) in per.items()))
    last = list(sets.values())[-1]
    worst = max(total for by_order in last["graph_at_exact"].values()
                for total, _ in by_order.values())
    lines += ["", f"The last set holds every pair the cubic force reaches ({last['pairs']} of "
              f"the model's pairs): no slave is left that the masters drive, and its graph "
              f"at the exact cycles is exact to {worst:.1e}. It is the reduced model's "
              "invariant subspace, not a reduction of it."]
    two = rec["two_by_two"]
    lines += ["", f"The 2 x 2 panel alike: its automatic masters ({two['pairs']} pairs) leave "
              f"{two['reachable_slaves']} slave pairs that the force reaches; its graph of "
              "order 7 at the exact cycles is exact to " + ", ".join(
                  f"{e:.1e} at {f} lambda_cr" for f, e in two["graph_at_exact"].items()) + "."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
