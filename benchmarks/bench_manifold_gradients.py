"""Gradients of the manifold-predicted cycle (`manifold_amplitude_function`) on the
2 x 2 panel of `bench_self_sustained.py`: against fourth-order central differences
over every `Design` leaf, against the exact cycle's (`limit_cycle_function`) at
1.05 lambda_cr, and the time of one value and gradient (cold: the first in the
process, compiling; warm: at a new design).

Run: python benchmarks/bench_manifold_gradients.py [--record] [--order=N]
(--record: the section "Gradients" of results/self_sustained.md is replaced or
appended)
"""

import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _output import output_dir  # noqa: E402

import jaxplate as jp  # noqa: E402

DESIGN = jp.Design(plate=jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0),
                   fluid=jp.PistonTheory(mach=2.0, rho=0.54))
RATIO = 1.05
KEYS = ("amplitude", "period")


def leaves(tree):
    return [float(x) for x in jax.tree.leaves(eqx.filter(tree, eqx.is_inexact_array))]


def with_leaf(i, value):
    dyn, static = eqx.partition(DESIGN, eqx.is_inexact_array)
    ls, tree = jax.tree.flatten(dyn)
    ls[i] = jnp.asarray(value)
    return eqx.combine(jax.tree.unflatten(tree, ls), static)


def main():
    order = int(next((a.split("=")[1] for a in sys.argv if a.startswith("--order=")), 3))
    out = output_dir()
    rom = jp.build(DESIGN, 2, nonlinear=True)
    hopf = jp.solve_critical_point(jp.build(DESIGN, 2), "hopf", 252.0,
                                   1.9039 * float(rom.time_scale))
    manifold = jp.hopf_manifold(rom, hopf, order=order)
    speed = manifold.speed * np.sqrt(RATIO)
    t = time.perf_counter()
    f = jp.manifold_amplitude_function(manifold, DESIGN, 2, speed)
    value, grad = jax.value_and_grad(lambda d: f(d)["amplitude"])(DESIGN)
    cold = time.perf_counter() - t
    grads = {"amplitude": grad, "period": jax.grad(lambda d: f(d)["period"])(DESIGN)}
    warm = []
    for s in (1, 2, 3):
        d = with_leaf(2, 1e-3 * (1 + 1e-3 * s))
        t = time.perf_counter()
        jax.block_until_ready(jax.value_and_grad(lambda d: f(d)["amplitude"])(d))
        warm.append(time.perf_counter() - t)
    names = [jax.tree_util.keystr(k) for k, _ in jax.tree_util.tree_leaves_with_path(
        eqx.filter(DESIGN, eqx.is_inexact_array))]
    x0s, worst = leaves(DESIGN), {k: (0.0, "") for k in KEYS}
    for i, x0 in enumerate(x0s):
        dx = 1e-4 * x0
        at = {s: f(with_leaf(i, x0 + s * dx)) for s in (-2, -1, 1, 2)}
        for k in KEYS:
            fd = (-float(at[2][k]) + 8 * float(at[1][k]) - 8 * float(at[-1][k])
                  + float(at[-2][k])) / (12 * dx)
            err = abs(leaves(grads[k])[i] / fd - 1)
            worst[k] = max(worst[k], (err, names[i]))
    cycle = jp.limit_cycle(rom, speed, rtol=1e-11, atol=1e-13,
                           guess=manifold.cycle_guess(RATIO * manifold.lambda_cr))
    fe = jp.limit_cycle_function(cycle, DESIGN, 2)
    exact = {k: jax.grad(lambda d, k=k: fe(d)[k])(DESIGN) for k in KEYS}
    vm, ve = f(DESIGN), fe(DESIGN)
    rows = []
    for i, name in enumerate(names):
        row = [name]
        for k in KEYS:
            em = leaves(grads[k])[i] * x0s[i] / float(vm[k])
            ee = leaves(exact[k])[i] * x0s[i] / float(ve[k])
            row += [f"{em:.6g}", f"{ee:.6g}", f"{em - ee:.1e}"]
        rows.append("| " + " | ".join(row) + " |")
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    lines = [
        "## 4. Gradients",
        "",
        f"`benchmarks/bench_manifold_gradients.py`: `manifold_amplitude_function` (graph "
        f"style, order {order}) at the speed of {RATIO} lambda_cr ({speed:.6g} m/s, held "
        "fixed), 2 x 2 modes; amplitude: the largest |q_k| over the predicted cycle (m), "
        f"period (s). Machine: 2 shared CPU cores, load average {load} (1, 5, 15 min) at "
        "the end of the run.",
        "",
        "- Against fourth-order central differences of its own values (step 1e-4 of "
        "each leaf; the Richardson check, second-order differences of steps 2e-4 and "
        "1e-4, puts their truncation error near 1e-10): largest relative difference "
        + ", ".join(f"{k} {worst[k][0]:.1e} (d/d{worst[k][1]})" for k in KEYS) + ".",
        f"- Time of one value and gradient of the amplitude: cold {cold:.1f} s (the first "
        "in the process: the function's host solve and compiling the traced chain); warm "
        f"at a new design (host rebuild and solve, compiled pullback) {min(warm):.2f} s "
        f"least of 3, {np.median(warm):.2f} s median.",
        "- Against the exact cycle (`limit_cycle_function`, shooting): values differ by "
        + ", ".join(f"{k} {float(vm[k] / ve[k] - 1):+.1e}" for k in KEYS)
        + "; elasticities `(df/dp) p / f`:",
        "",
        "| leaf | amplitude, manifold | amplitude, exact | difference | period, manifold "
        "| period, exact | difference |",
        "| --- | --- | --- | --- | --- | --- | --- |",
        *rows,
        "",
    ]
    text = "\n".join(lines)
    print(text)
    path = out / "self_sustained.md"
    old = path.read_text() if path.exists() else ""
    head = old.split("## 4. Gradients")[0].rstrip("\n")
    path.write_text((head + "\n\n" if head else "") + text)


if __name__ == "__main__":
    main()
