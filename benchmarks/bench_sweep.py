"""Design sweeps: designs per second of `jaxplate.sweep` (vmapped, chunked, sharded)
against a Python loop of one jitted call per design, and over 1, 2, 4 devices.

Three cases, 256 designs each:

- `divergence(h)`: the first divergence speed of the seed plate in water (two-sided
  potential flow, Ns = 3, N1 = 8) over 256 thicknesses: the fluid kernel depends on
  the aspect ratio only, which `sweep` passes unbatched (equal across the batch), so
  it is computed once per chunk.
- `divergence(h, a)`: the same over 16 x 16 thicknesses and lengths: the kernel
  quadrature is done for every design.
- `flutter(h, M)`: the coalescence-flutter speed of an aluminium panel under piston
  theory (modes (8, 1)) over 16 x 16 thicknesses and Mach numbers, Newton on its
  defining system from one start (`critical_speed_function`).

Baseline: the same function, `eqx.filter_jit`-ed, called once per design from
Python (designs sliced beforehand), warm. Sweep: warm (the compiled program is reused
from the first call; its compile time is reported separately), several chunk sizes,
`method="vmap"` (vectorised) and `"map"` (one design after another inside the compiled
chunk, `lax.map`) where the two differ.
Both are checked against each other (1e-12 relative) before a time is printed. Devices:
each count in a subprocess with `XLA_FLAGS=--xla_force_host_platform_device_count=N`
(forced host devices share the machine's cores: this measures the sharded path's
overhead and the parallelism XLA finds on the CPU, not extra hardware).
Minimum of `REPEATS`.

Device counts use the first method listed for each case in `CASES`.

Run: python benchmarks/bench_sweep.py [--record]   (about 6 minutes on 2 cores)
"""

import json
import os
import platform
import subprocess
import sys
import time

REPEATS = 3
CHUNKS = (8, 32, 128)
DEVICE_COUNTS = (1, 2, 4)
# Chunk of the device rows. 128 (64 designs per device) hung the vmapped Newton
# sweep (`flutter(h, M)`) over 2 forced host devices on this 2-core machine, inside
# the first execution (XLA's CPU collectives in the while loop's stopping test, no
# CPU used); 64 ran.
DEVICE_CHUNK = 64
WORKER_TIMEOUT = 300  # seconds; a hung worker is reported, not waited for
#: Case -> sweep methods measured (the first is also used for the device counts).
CASES = {"divergence(h)": ("vmap",), "divergence(h, a)": ("map", "vmap"),
         "flutter(h, M)": ("vmap", "map")}


def _setup(name):
    import equinox as eqx
    import jax
    import numpy as np

    import jaxplate as jp

    if name.startswith("divergence"):
        design = jp.Design(jp.Plate(), jp.PotentialFlow(circulation_modes=8))

        def fn(d):
            return jp.build(d, 3).divergence_speeds()[0]

        if name == "divergence(h)":
            grid = {"plate.h": np.linspace(0.015, 0.025, 256)}
        else:
            grid = {"plate.h": np.linspace(0.015, 0.025, 16),
                    "plate.a": np.linspace(0.45, 0.55, 16)}
    else:
        design = jp.Design(jp.Plate(h=0.002, E=7e10, rho=2700.0),
                           jp.PistonTheory(mach=2.0, aerodynamic_damping=False))
        model = jp.build(design, (8, 1))
        v_hi = float(design.fluid.speed_for_lambda(design.plate, 800.0))
        point = [p for _, p in jp.critical_points(model, v_hi, num=41)
                 if p is not None and p.kind != "divergence"][0]
        fn = jp.critical_speed_function(point, design, (8, 1))
        grid = {"plate.h": np.linspace(0.0019, 0.0021, 16),
                "fluid.mach": np.linspace(1.9, 2.1, 16)}
    designs, _ = jp.design_grid(design, grid)
    return eqx, jax, np, jp, fn, designs


def _best(run):
    best = float("inf")
    out = None
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        out = run()
        best = min(best, time.perf_counter() - t0)
    return out, best


def measure(name, chunks, with_loop, methods):
    """Loop and sweep rates in this process (its device count)."""
    eqx, jax, np, jp, fn, designs = _setup(name)
    n = designs.plate.h.shape[0]
    row = {"function": name, "designs": n, "devices": len(jax.devices())}
    first = jp.sweep(fn, designs, chunk_size=chunks[0], method=methods[0], progress=False)
    reference = first.values
    if with_loop:
        one = eqx.filter_jit(fn)
        singles = [jax.tree.map(lambda x: x[i], designs) for i in range(n)]
        t0 = time.perf_counter()
        jax.block_until_ready(one(singles[0]))
        row["loop_compile_seconds"] = time.perf_counter() - t0

        def loop():
            return np.array([float(one(d)) for d in singles])

        values, t = _best(loop)
        np.testing.assert_allclose(values, reference, rtol=1e-12)
        row["loop_designs_per_second"] = n / t
    row["sweep"] = []
    for method in methods:
        for c in chunks:
            res = first if (c, method) == (chunks[0], methods[0]) else jp.sweep(
                fn, designs, chunk_size=c, method=method, progress=False)  # compiles
            compile_seconds = res.stats["compile_seconds"]
            res, t = _best(lambda c=c, m=method: jp.sweep(fn, designs, chunk_size=c, method=m,
                                                          progress=False))
            np.testing.assert_allclose(res.values, reference, rtol=1e-12)
            assert res.num_failed == 0 and res.stats["output_devices"] == row["devices"]
            row["sweep"].append({"method": method, "chunk_size": res.stats["chunk_size"],
                                 "compile_seconds": compile_seconds,
                                 "designs_per_second": n / t,
                                 "chunk_bytes": res.stats["chunk_bytes"]})
    return row


def worker(devices, name):
    os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    import jax

    jax.config.update("jax_enable_x64", True)
    assert len(jax.devices()) == devices
    print(json.dumps(measure(name, (DEVICE_CHUNK,), with_loop=False,
                             methods=CASES[name][:1])))


def main():
    sys.path.insert(0, os.path.dirname(__file__))
    from _output import output_dir

    out = output_dir()
    import jax

    jax.config.update("jax_enable_x64", True)
    load = os.getloadavg()
    rows = []
    for name, methods in CASES.items():
        row = measure(name, CHUNKS, with_loop=True, methods=methods)
        rows.append(row)
        print(json.dumps(row), flush=True)
    devices = []
    for name in CASES:
        for k in DEVICE_COUNTS:
            env = dict(os.environ, JAX_PLATFORMS="cpu")
            env.pop("XLA_FLAGS", None)
            try:
                r = subprocess.run([sys.executable, os.path.abspath(__file__), "--worker",
                                    str(k), name], capture_output=True, text=True, env=env,
                                   check=True, timeout=WORKER_TIMEOUT)
                d = json.loads(r.stdout.strip().splitlines()[-1])
            except subprocess.TimeoutExpired:
                d = {"function": name, "devices": k, "timed_out": WORKER_TIMEOUT}
            devices.append(d)
            print(json.dumps(d), flush=True)
    machine = {"cpus": os.cpu_count(), "platform": platform.platform(),
               "load_average_at_start": load, "jax": jax.__version__}
    (out / "sweep.json").write_text(json.dumps({"machine": machine, "loop_vs_sweep": rows,
                                                "devices": devices}, indent=2))
    lines = [
        "# Design sweeps: vmapped, chunked, sharded against a Python loop",
        "",
        f"Measured on this {os.cpu_count()}-core CPU machine (no GPU), shared with other "
        f"work (load average {load[0]:.1f} at the start), float64, jax {jax.__version__}. "
        "Warm rates (compiled), minimum of "
        f"{REPEATS}; every sweep checked against the loop to 1e-12 first. "
        "`benchmarks/bench_sweep.py` says what is timed.",
        "",
        "## One device: loop of jitted calls against `jaxplate.sweep`",
        "",
        "| function | designs | loop designs/s (compile s) | method | chunk | compile s | "
        "sweep designs/s | speed-up | XLA MB per chunk |",
        "|---|---:|---:|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        for s in r["sweep"]:
            b = s["chunk_bytes"]
            lines.append(
                f"| {r['function']} | {r['designs']} | {r['loop_designs_per_second']:.1f} "
                f"({r['loop_compile_seconds']:.1f}) | {s['method']} | {s['chunk_size']} | "
                f"{s['compile_seconds']:.1f} | {s['designs_per_second']:.1f} | "
                f"{s['designs_per_second'] / r['loop_designs_per_second']:.2f} | "
                f"{'n/a' if b is None else f'{b / 1e6:.1f}'} |")
    lines += [
        "",
        f"## Forced host devices (chunk {DEVICE_CHUNK}, sharded over the batch axis)",
        "",
        "| function | method | devices | compile s | designs/s | vs 1 device |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for d in devices:
        if "timed_out" in d:
            lines.append(f"| {d['function']} | | {d['devices']} | | timed out "
                         f"({d['timed_out']} s) | |")
            continue
        base = [x for x in devices if x["function"] == d["function"] and x["devices"] == 1][0]
        s, s1 = d["sweep"][0], base["sweep"][0]
        lines.append(f"| {d['function']} | {s['method']} | {d['devices']} | "
                     f"{s['compile_seconds']:.1f} | "
                     f"{s['designs_per_second']:.1f} | "
                     f"{s['designs_per_second'] / s1['designs_per_second']:.2f} |")
    lines += [
        "",
        "Forced host devices are XLA CPU devices on the same two cores: more than two "
        "cannot add compute, so these rows measure the sharded path's overhead and how "
        "the two cores are shared, not a multi-GPU speed-up.",
        "",
        "`divergence(h, a)`: the kernel's `lax.cond` on the aspect ratio (one panel a "
        "side near the square, 4 x 4 panels elsewhere, `_physics/kernels.py`) becomes a "
        "select under `vmap` with a batched aspect ratio, so every design pays for both "
        "branches; the loop, and `method=\"map\"` (`lax.map`: one design after another "
        "in the compiled chunk), take only the one-panel branch.",
        "",
        "`method=\"map\"` over several devices: the rate falls as 1/devices, so XLA "
        "did not split the `lax.map` loop over the sharded batch axis: every device ran "
        "the whole chunk. Shard with `\"vmap\"`.",
    ]
    (out / "sweep.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        worker(int(sys.argv[2]), sys.argv[3])
    else:
        main()
