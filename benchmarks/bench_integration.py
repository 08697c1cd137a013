"""Time integration: diffrax (jaxplate.simulate) against SciPy solve_ivp.

The seed plate in water, Ns = 4 (16 modes, dense cubic tensor), N1 = 12, at
V = 300 m/s (below divergence), released from 0.5 h in mode (1,1) and 0.1 h in
(2,1), integrated over 200 periods of the first wet mode. The baselines use a
NumPy right-hand side with the same matrices and the same dense tensor, measured
in the same run: SciPy DOP853 and RK45. The reference solution is DOP853 at
rtol = 1e-12, checked against diffrax Tsit5 at rtol = 1e-12.

Error: max over 201 saved times of |theta - theta_ref| / max |theta_ref|.
diffrax runs Tsit5 and Dopri8 on `ReducedModel.frozen_vector_field` (Gamma formed
once per speed, the cubic tensor in symmetric-reduced form with M^-1 folded in).
Times: diffrax warm (compiled once per tolerance, compile reported separately),
minimum of 3 repeats; SciPy single run (they take seconds).
Also: throughput of jax.vmap over 64 flow speeds against a Python loop.

Run: python benchmarks/bench_integration.py  (about 8 minutes on 2 cores)
"""

import json
import time

import jax

jax.config.update("jax_enable_x64", True)

import diffrax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _output import output_dir  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import jaxplate as jp  # noqa: E402

V = 300.0
PERIODS = 200
SAVES = 201


def build():
    plate = jp.Plate()
    linear = jp.linear_model(plate, jp.PotentialFlow(circulation_modes=12), 4)
    rom = jp.reduced_model(linear, jp.vonkarman_terms(plate, 4, method="dense"))
    n = rom.size
    theta0 = np.zeros(n)
    theta0[0] = 0.5 * float(plate.h)
    theta0[4] = 0.1 * float(plate.h)  # mode (2, 1)
    duration = PERIODS * 2 * np.pi / float(linear.natural_frequencies()[0])
    return rom, theta0, duration


def numpy_rhs(rom):
    n = rom.size
    minv = np.linalg.inv(np.asarray(rom.linear.mass))
    c = np.asarray(rom.linear.damping_at(V))
    k = np.asarray(rom.linear.stiffness_at(V))
    t4 = np.asarray(rom.nonlinear.cubic_tensor)
    a_lin = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ k, -minv @ c]])
    minv_t = np.tensordot(minv, t4, axes=(1, 0))  # fold M^-1 into the tensor

    def rhs(t, y):
        th = y[:n]
        out = a_lin @ y
        out[n:] -= ((minv_t @ th) @ th) @ th
        return out

    return rhs


def scipy_run(rhs, y0, duration, method, rtol):
    ts = np.linspace(0, duration, SAVES)
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0, duration), y0, method=method, rtol=rtol, atol=rtol * 1e-6,
                    t_eval=ts)
    return time.perf_counter() - t0, sol.y.T, sol.nfev


def main():
    out = output_dir()
    rom, theta0, duration = build()
    n = rom.size
    y0 = np.concatenate([theta0, np.zeros(n)])
    rhs = numpy_rhs(rom)
    # Consistency of the two right-hand sides (SI vs nondimensional).
    z = np.asarray(rom.from_si(theta0, 0.3 * theta0))
    f_jax = np.asarray(rom.vector_field(0.0, jnp.asarray(z), V))
    f_np = rhs(0.0, np.concatenate([theta0, 0.3 * theta0]))
    scale = np.concatenate([np.full(n, float(rom.length) * float(rom.time_scale)),
                            np.full(n, float(rom.length) * float(rom.time_scale) ** 2)])
    assert np.allclose(f_np, f_jax * scale, rtol=1e-12, atol=1e-12 * np.abs(f_np).max())

    print("reference (DOP853, rtol 1e-12) ...", flush=True)
    t_ref, ref, _ = scipy_run(rhs, y0, duration, "DOP853", 1e-12)
    ref_theta = ref[:, :n]
    amp = np.abs(ref_theta).max()
    check = jp.simulate(rom, V, theta0, np.zeros(n), duration, num_saves=SAVES, rtol=1e-12,
                        atol=1e-14, max_steps=10_000_000)
    ref_check = float(np.abs(np.asarray(check.theta) - ref_theta).max() / amp)
    print(f"  reference vs diffrax rtol 1e-12: {ref_check:.2e}")

    rows = []
    for name, solver, tols in (
        ("diffrax Tsit5", diffrax.Tsit5(), (1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)),
        ("diffrax Dopri8", diffrax.Dopri8(), (1e-6, 1e-8, 1e-10, 1e-11)),
    ):
        for rtol in tols:
            def run():
                sim = jp.simulate(rom, V, theta0, np.zeros(n), duration, num_saves=SAVES,
                                  rtol=rtol, atol=rtol * 1e-2, max_steps=10_000_000,
                                  solver=solver)
                sim.theta.block_until_ready()
                return sim

            t0 = time.perf_counter()
            sim = run()
            first = time.perf_counter() - t0
            times = []
            for _ in range(3):
                t0 = time.perf_counter()
                sim = run()
                times.append(time.perf_counter() - t0)
            assert sim.successful
            err = float(np.abs(np.asarray(sim.theta) - ref_theta).max() / amp)
            rows.append({"solver": name, "rtol": rtol, "seconds": min(times),
                         "compile_s": first - min(times), "error": err,
                         "steps": int(sim.num_steps)})
            print(rows[-1], flush=True)
    for method, tols in (("DOP853", (1e-6, 1e-8, 1e-10)), ("RK45", (1e-5, 1e-6, 1e-7))):
        for rtol in tols:
            secs, y, nfev = scipy_run(rhs, y0, duration, method, rtol)
            err = float(np.abs(y[:, :n] - ref_theta).max() / amp)
            rows.append({"solver": f"scipy {method}", "rtol": rtol, "seconds": secs,
                         "compile_s": 0.0, "error": err, "nfev": int(nfev)})
            print(rows[-1], flush=True)

    # Speed-up at equal error: interpolate log time vs log error of each curve.
    def curve(name):
        r = sorted((x for x in rows if x["solver"] == name), key=lambda x: x["error"])
        return np.log10([x["error"] for x in r]), np.log10([x["seconds"] for x in r])

    speedups = {}
    for mine in ("diffrax Tsit5", "diffrax Dopri8"):
        ex, tx = curve(mine)
        for name in ("scipy DOP853", "scipy RK45"):
            e, t = curve(name)
            lo, hi = max(e.min(), ex.min()), min(e.max(), ex.max())
            if lo < hi:
                grid = np.linspace(lo, hi, 5)
                ratio = 10 ** (np.interp(grid, e, t) - np.interp(grid, ex, tx))
                speedups[f"{mine} vs {name}"] = {
                    "error_range": [10**lo, 10**hi], "min": float(ratio.min()),
                    "max": float(ratio.max())}

    # vmap throughput over 64 speeds (shorter run: 20 periods).
    speeds = jnp.linspace(50.0, 350.0, 64)
    short = duration / 10

    def final(v):
        return jp.simulate(rom, v, theta0, np.zeros(n), short, num_saves=2, rtol=1e-8,
                           atol=1e-10).theta[-1]

    batched = jax.jit(jax.vmap(final))
    t0 = time.perf_counter()
    out = batched(speeds).block_until_ready()
    vmap_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = batched(speeds).block_until_ready()
    vmap_warm = time.perf_counter() - t0
    one = final(speeds[10]).block_until_ready()
    assert np.allclose(out[10], one, rtol=1e-8, atol=1e-14)
    t0 = time.perf_counter()
    for v in speeds[:8]:
        final(v).block_until_ready()
    loop_per = (time.perf_counter() - t0) / 8
    vmap = {"speeds": 64, "periods": PERIODS // 10, "vmap_seconds": vmap_warm,
            "vmap_compile_s": vmap_first - vmap_warm, "per_trajectory_vmap": vmap_warm / 64,
            "per_trajectory_loop": loop_per}
    print(vmap)

    result = {"rows": rows, "speedup_at_equal_error": speedups, "vmap": vmap,
              "reference_check": ref_check, "reference_seconds": t_ref}
    (out / "integration.json").write_text(json.dumps(result, indent=2))
    lines = [
        "# Integration: diffrax against SciPy solve_ivp",
        "",
        f"Seed plate in water, Ns = 4 (16 modes, dense cubic tensor), V = {V} m/s, "
        f"{PERIODS} periods of the first wet mode, {SAVES} saved times. Error: max "
        "|theta - theta_ref| / max |theta_ref|, reference DOP853 at rtol 1e-12 "
        f"(agrees with diffrax at rtol 1e-12 to {ref_check:.1e}). diffrax times are "
        "warm (after compilation, compile time separate), min of 3; SciPy single runs "
        "with a NumPy right-hand side on the same dense tensor. atol = 1e-2 rtol "
        "(diffrax, nondimensional state in thicknesses) and 1e-6 rtol (SciPy, metres).",
        "",
        "| solver | rtol | error | seconds | compile s | steps / nfev |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        work = r.get("steps", r.get("nfev"))
        lines.append(f"| {r['solver']} | {r['rtol']:.0e} | {r['error']:.2e} | "
                     f"{r['seconds']:.3f} | {r['compile_s']:.2f} | {work} |")
    lines += ["", "Speed-up of diffrax at equal error (interpolated on the log-log curves):", ""]
    for name, s in speedups.items():
        lines.append(f"- {name}: {s['min']:.1f}x to {s['max']:.1f}x for errors "
                     f"{s['error_range'][0]:.1e} to {s['error_range'][1]:.1e}")
    lines += ["", f"vmap over 64 speeds ({PERIODS // 10} periods each, rtol 1e-8): "
              f"{vmap['vmap_seconds']:.2f} s warm ({vmap['per_trajectory_vmap'] * 1e3:.1f} ms "
              f"per trajectory) against {vmap['per_trajectory_loop'] * 1e3:.1f} ms per "
              f"trajectory in a Python loop of jitted calls; vmap compile "
              f"{vmap['vmap_compile_s']:.1f} s."]
    (out / "integration.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
