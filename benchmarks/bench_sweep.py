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

Baseline of a change: `--baseline DIR` (a clean clone of an earlier commit) also
measures the `BASELINE_CASE` (loop, and `method="vmap"` over `CHUNKS`) with the
`jaxplate` package of `DIR` in a subprocess of the same run, e.g. the kernel's
`lax.cond` before its batching rule (`_physics/kernels.py`).

Run: python benchmarks/bench_sweep.py [--record] [--baseline DIR]   (about 7 minutes
on 2 cores)
"""

import argparse
import importlib.util
import json
import os
import pathlib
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
CASES = {"divergence(h)": ("vmap",), "divergence(h, a)": ("vmap", "map"),
         "flutter(h, M)": ("vmap", "map")}
#: Case (and method) measured again with the package of `--baseline`.
BASELINE_CASE, BASELINE_METHOD = "divergence(h, a)", "vmap"


def _import_jaxplate_from(checkout):
    """Import `jaxplate` from the checkout `checkout` (its package folder), ahead of
    the editable install of this one."""
    package = pathlib.Path(checkout).resolve() / "jaxplate"
    spec = importlib.util.spec_from_file_location(
        "jaxplate", package / "__init__.py", submodule_search_locations=[str(package)])
    module = importlib.util.module_from_spec(spec)
    sys.modules["jaxplate"] = module
    spec.loader.exec_module(module)
    return module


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


def baseline_worker(checkout):
    """The `BASELINE_CASE` row with the `jaxplate` of `checkout`, as JSON on stdout."""
    jaxplate = _import_jaxplate_from(checkout)
    import jax

    jax.config.update("jax_enable_x64", True)
    row = measure(BASELINE_CASE, CHUNKS, with_loop=True, methods=(BASELINE_METHOD,))
    row["package"] = os.path.dirname(jaxplate.__file__)
    commit = subprocess.run(["git", "-C", checkout, "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True)
    row["commit"] = commit.stdout.strip() or None
    print(json.dumps(row))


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
    parser = argparse.ArgumentParser()
    parser.add_argument("--record", action="store_true")
    parser.add_argument("--baseline", default=None,
                        help="a clean clone of an earlier commit to measure "
                             f"{BASELINE_CASE} with, in the same run")
    args = parser.parse_args()
    import jax

    jax.config.update("jax_enable_x64", True)
    load = os.getloadavg()
    rows = []
    for name, methods in CASES.items():
        row = measure(name, CHUNKS, with_loop=True, methods=methods)
        rows.append(row)
        print(json.dumps(row), flush=True)
    baseline = None
    if args.baseline is not None:
        env = dict(os.environ, JAX_PLATFORMS="cpu")
        env.pop("XLA_FLAGS", None)
        r = subprocess.run([sys.executable, os.path.abspath(__file__), "--baseline-worker",
                            args.baseline], capture_output=True, text=True, env=env,
                           check=True, timeout=WORKER_TIMEOUT)
        baseline = json.loads(r.stdout.strip().splitlines()[-1])
        print(json.dumps(baseline), flush=True)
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
                                                "baseline": baseline, "devices": devices},
                                               indent=2))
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
    if baseline is not None:
        now = [r for r in rows if r["function"] == BASELINE_CASE][0]
        lines += [
            "",
            f"## `{BASELINE_CASE}` with `method=\"{BASELINE_METHOD}\"`: baseline "
            f"{baseline['commit']} against this checkout, same run",
            "",
            "| jaxplate | loop designs/s | chunk | compile s | sweep designs/s | "
            "speed-up on its loop | XLA MB per chunk |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for label, r in ((f"baseline {baseline['commit']}", baseline), ("this checkout", now)):
            for s in r["sweep"]:
                if s["method"] != BASELINE_METHOD:
                    continue
                b = s["chunk_bytes"]
                lines.append(
                    f"| {label} | {r['loop_designs_per_second']:.1f} | {s['chunk_size']} | "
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
        "side near the square, 4 x 4 panels elsewhere, `_physics/kernels.py`) would "
        "become a select under `vmap` with a batched aspect ratio, every design paying "
        "for both branches (the baseline above, where measured). Its custom batching rule "
        "(`_batchable_derivatives`) runs a `lax.map` of the `cond` on CPU instead, so "
        "each design takes its own (here the one-panel) branch, as in the loop and "
        "`method=\"map\"`; the rest of the design's work is vectorised.",
        "",
        "A `lax.map` over a sharded batch axis (`method=\"map\"`; and on CPU the "
        "kernel's batching rule inside `divergence(h, a)` with `vmap`) is a loop that XLA "
        "did not split over the devices in the record before this one (the rate of "
        "`method=\"map\"` fell as 1/devices: every device ran the whole chunk).",
    ]
    (out / "sweep.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        worker(int(sys.argv[2]), sys.argv[3])
    elif len(sys.argv) > 1 and sys.argv[1] == "--baseline-worker":
        baseline_worker(sys.argv[2])
    else:
        main()
