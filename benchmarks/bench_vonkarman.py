"""von Karman terms: dense tensor against matrix-free evaluation, Ns = 2 .. 30.

For each `Ns` (N = Ns^2 modes) measures, separately: compile time and run time of
the dense-tensor build, compile time of one force evaluation, and time per force
evaluation (warm-up, `block_until_ready`, repeat, minimum). The answer is checked
before any time is printed: dense against matrix-free (relative 1e-12) where the
dense tensor is formed, and the matrix-free force against the gradient of its own
potential (a different code path: cosine coefficients, not the projected
`L(F, w)`) everywhere. The dense tensor is skipped once it would exceed
`DENSE_BYTES_MAX` (its build needs about four tensors of memory).

Run `python benchmarks/bench_vonkarman.py`; writes `vonkarman.json`
and `vonkarman.md` to a scratch folder, or to `benchmarks/results/` with `--record`.
"""

import json
import os
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _output import output_dir  # noqa: E402

from jaxplate._physics.plate import Plate  # noqa: E402
from jaxplate._physics.vonkarman import vonkarman_terms  # noqa: E402
from jaxplate._physics.vonkarman.dense import _dense_build  # noqa: E402
from jaxplate._physics.vonkarman.matrix_free import _grid_tables  # noqa: E402

NS = list(range(2, 11)) + [12, 14, 16, 20, 25, 30]
DENSE_BYTES_MAX = 1.0e9
REPEATS = 20
HERE = os.path.dirname(os.path.abspath(__file__))


def _min_time(fn, *args, repeats=REPEATS):
    jax.block_until_ready(fn(*args))  # warm up
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def _compile(fn, *args, **static):
    t0 = time.perf_counter()
    compiled = fn.lower(*args, **static).compile()
    return compiled, time.perf_counter() - t0


def _looped(terms, q, count):
    """Per-call time inside one jitted loop (no dispatch overhead)."""

    def body(_, x):
        return x + 1e-30 * terms(x)

    fn = jax.jit(lambda t, x: jax.lax.fori_loop(0, count, body, x))
    fn = fn.lower(terms, q).compile()
    return _min_time(fn, terms, q, repeats=3) / count


def _rel(x, y):
    return float(jnp.max(jnp.abs(x - y)) / jnp.max(jnp.abs(y)))


def main():
    plate = Plate(a=0.7, b=0.4, h=0.01)
    k = jnp.zeros(2)
    force = jax.jit(lambda terms, q: terms(q))
    grad_u = jax.jit(lambda terms, q: jax.grad(terms.potential)(q))
    rows = []
    for ns in NS:
        n = ns * ns
        q = jnp.asarray(np.random.default_rng(ns).normal(size=n) * 1e-2)
        row = {"Ns": ns, "N": n}

        tm = vonkarman_terms(plate, ns, method="matrix_free")
        f_mf, c_mf = _compile(force, tm, q)
        r_mf = f_mf(tm, q)
        err_grad = _rel(grad_u(tm, q), r_mf)
        assert err_grad < 1e-12, (ns, err_grad)
        tab_bytes = sum(v.nbytes for v in _grid_tables(ns).values())
        row.update(
            mf_compile_s=c_mf,
            mf_eval_s=_min_time(f_mf, tm, q),
            mf_eval_in_loop_s=_looped(tm, q, 200),
            mf_bytes=int(tab_bytes),
            mf_check_grad_potential_rel=err_grad,
        )

        dense_bytes = 8 * n**4
        row["dense_bytes"] = int(dense_bytes)
        if dense_bytes <= DENSE_BYTES_MAX:
            build, c_build = _compile(_dense_build, plate, k, ns=ns, edges="movable", shell=False)
            t0 = time.perf_counter()
            jax.block_until_ready(build(plate, k))
            run_build = time.perf_counter() - t0
            td = vonkarman_terms(plate, ns, method="dense")
            f_d, c_d = _compile(force, td, q)
            err = _rel(f_d(td, q), r_mf)
            assert err < 1e-12, (ns, err)
            row.update(
                dense_build_compile_s=c_build,
                dense_build_run_s=run_build,
                dense_compile_s=c_d,
                dense_eval_s=_min_time(f_d, td, q, repeats=5 if n > 49 else REPEATS),
                dense_eval_in_loop_s=_looped(td, q, 200 if n <= 49 else 5),
                dense_vs_mf_rel=err,
            )
            del td, build
        rows.append(row)
        print(
            f"Ns={ns:2d} N={n:4d}  matrix-free: compile {c_mf:6.3f} s, "
            f"eval {row['mf_eval_s'] * 1e3:8.4f} ms "
            f"(in loop {row['mf_eval_in_loop_s'] * 1e3:8.4f})"
            + (
                f" | dense: build {row['dense_build_compile_s']:6.2f} s compile + "
                f"{row['dense_build_run_s']:7.3f} s run, eval "
                f"{row['dense_eval_s'] * 1e3:9.4f} ms "
                f"(in loop {row['dense_eval_in_loop_s'] * 1e3:9.4f}), {dense_bytes / 1e6:8.1f} MB, "
                f"agree {row['dense_vs_mf_rel']:.1e}"
                if "dense_eval_s" in row
                else f" | dense skipped ({dense_bytes / 1e9:.1f} GB tensor)"
            ),
            flush=True,
        )

    meta = {
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "plate": {"a": 0.7, "b": 0.4, "h": 0.01},
        "dense_bytes_max": DENSE_BYTES_MAX,
        "repeats": REPEATS,
    }
    res = str(output_dir())
    with open(os.path.join(res, "vonkarman.json"), "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=1)
    lines = [
        "# von Karman terms: dense tensor vs matrix-free",
        "",
        f"`python benchmarks/bench_vonkarman.py` on {meta['device']} "
        f"({meta['cpu_count']} cores), jax {meta['jax']}, float64. Force evaluation "
        f"times are the minimum of {REPEATS} warm repeats (5 for the largest dense "
        "tensors); compile times are measured separately. Every row was checked "
        "before timing: dense vs matrix-free, and matrix-free force vs the "
        "gradient of its potential (relative error shown). 'eval' is one jitted "
        "call from Python (includes dispatch, ~0.05-0.1 ms); 'loop' is the cost per "
        "call inside a jitted `fori_loop` (what an ODE right-hand side pays). The "
        f"dense tensor is skipped beyond {DENSE_BYTES_MAX / 1e9:.0f} GB (Ns >= 11).",
        "",
        "| Ns | N | mf compile s | mf eval ms | mf loop ms | mf check "
        "| dense build (compile + run) s | dense compile s | dense eval ms "
        "| dense loop ms | dense MB | dense vs mf |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        if "dense_eval_s" in r:
            dense = (
                f"{r['dense_build_compile_s']:.2f} + {r['dense_build_run_s']:.3f} | "
                f"{r['dense_compile_s']:.3f} | {r['dense_eval_s'] * 1e3:.4f} | "
                f"{r['dense_eval_in_loop_s'] * 1e3:.4f} | "
                f"{r['dense_bytes'] / 1e6:.2f} | {r['dense_vs_mf_rel']:.1e}"
            )
        else:
            dense = f"skipped | | | | {r['dense_bytes'] / 1e6:.0f} | "
        lines.append(
            f"| {r['Ns']} | {r['N']} | {r['mf_compile_s']:.3f} | "
            f"{r['mf_eval_s'] * 1e3:.4f} | {r['mf_eval_in_loop_s'] * 1e3:.4f} | "
            f"{r['mf_check_grad_potential_rel']:.1e} | " + dense + " |"
        )
    with open(os.path.join(res, "vonkarman.md"), "w") as f:
        f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
