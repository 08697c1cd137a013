"""Flutter-margin optimization: optax on exact gradients against SciPy Nelder-Mead and
against the same optax loop on central finite-difference gradients.

The problem: the seed's steel plate in water (potential flow, Ns = 3, N1 = 5) with a
thickness varying along the flow at fixed mass, `h = h0 (1 + c20 P2(s) + c40 P4(s))`
(`jaxplate.VariableThicknessPlate`, `s = 2x/a - 1`), `c20` in [-0.6, 0.6], `c40` in
[-0.3, 0.3]; maximise the first divergence speed, followed by Newton from the last
iterate's point (`jaxplate.critical_speeds`). The optimum has `c20` at its bound and
`c40` inside.

1. optax (adam 0.05, `jaxplate.maximize_critical_speed`): one solve and one adjoint
   (implicit differentiation) per step.
2. The same `jaxplate.optimize` loop with the gradient by central differences
   (step 1e-6 in each coefficient): one solve and four more per step.
3. SciPy Nelder-Mead with the same bounds, on the same warm-started solves.

Each method runs until its own stopping rule (or its evaluation cap); reported are
the number of Newton solves (model builds) and the wall time until the objective
is within `1e-4` and `1e-6` (relative) of the best value any of them found. Warm:
each method runs once before it is timed (compilation excluded).

Run: python benchmarks/bench_optimize.py [--record]   (about 4 minutes on 2 cores)
"""

import json
import time

import jax
import jax.numpy as jnp

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import optax  # noqa: E402
import scipy.optimize  # noqa: E402
from _output import output_dir  # noqa: E402

import jaxplate as jp  # noqa: E402

MODES = 3
WATER = jp.PotentialFlow(rho=1000.0, circulation_modes=5)
BASE = jp.Plate(h=0.02)
BOUNDS = {"c20": (-0.6, 0.6), "c40": (-0.3, 0.3)}
LR = 0.05
MAX_STEPS = 80


def design_fn(p):
    z = 0.0 * p["c20"]
    coefficients = jnp.stack([z, z, p["c20"], z, p["c40"]])[:, None]
    return jp.Design(jp.VariableThicknessPlate(plate=BASE, coefficients=coefficients), WATER)


class Counter:
    """Newton solves and the best objective so far, against wall time."""

    def __init__(self):
        self.t0 = time.perf_counter()
        self.trace = []  # (solves, seconds, objective)
        self.solves = 0

    def add(self, solves, value=None):
        self.solves += solves
        if value is not None:
            self.trace.append((self.solves, time.perf_counter() - self.t0, float(value)))

    def reach(self, target):
        """Solves and seconds at the first objective <= target (minimised)."""
        for n, t, v in self.trace:
            if v <= target:
                return n, t
        return None, None


def start_point():
    model = jp.build(design_fn({"c20": jnp.asarray(0.0), "c40": jnp.asarray(0.0)}), MODES)
    return jp.solve_critical_point(model, "divergence", float(model.divergence_speeds()[0]))


def run_exact(point, v0):
    counter = Counter()
    p0 = {"c20": jnp.asarray(0.0), "c40": jnp.asarray(0.0)}

    def fn(params, state):
        cs = jp.critical_speeds(design_fn(params), MODES, state, v_ref=v0)
        counter.add(1, -jax.lax.stop_gradient(cs.minimum) / v0)
        return jp.Evaluation(-cs.ks / v0, state=cs.candidates, info={"v": cs.minimum})

    r = jp.optimize(fn, p0, bounds=BOUNDS, state=(point,), optimizer=optax.adam(LR),
                    max_steps=MAX_STEPS, progress=False)
    return counter, r


def run_fd(point, v0, eps=1e-6):
    """The same loop; the gradient of V by central differences (custom VJP)."""
    counter = Counter()
    state = {"point": point}
    p0 = {"c20": jnp.asarray(0.0), "c40": jnp.asarray(0.0)}

    def solve(c20, c40, p):
        model = jp.build(design_fn({"c20": jnp.asarray(c20), "c40": jnp.asarray(c40)}), MODES)
        return jp.solve_critical_point(model, "divergence", float(p.speed))

    @jax.custom_vjp
    def speed(c):
        return jnp.asarray(float(solve(float(c[0]), float(c[1]), state["point"]).speed))

    def fwd(c):
        c = np.asarray(c, float)
        q = solve(c[0], c[1], state["point"])
        state["point"] = q
        grad = []
        for k in range(2):
            e = np.zeros(2)
            e[k] = eps
            hi = float(solve(*(c + e), q).speed)
            lo = float(solve(*(c - e), q).speed)
            grad.append((hi - lo) / (2 * eps))
        counter.add(5, -float(q.speed) / v0)
        return jnp.asarray(float(q.speed)), jnp.asarray(grad)

    def bwd(grad, g):
        return (g * grad,)

    speed.defvjp(fwd, bwd)

    def fn(params, _):
        v = speed(jnp.stack([params["c20"], params["c40"]]))
        return jp.Evaluation(-v / v0)

    r = jp.optimize(fn, p0, bounds=BOUNDS, optimizer=optax.adam(LR), max_steps=MAX_STEPS,
                    progress=False)
    return counter, r


def run_nelder_mead(point, v0):
    counter = Counter()
    state = {"point": point}

    def f(c):
        model = jp.build(design_fn({"c20": jnp.asarray(c[0]), "c40": jnp.asarray(c[1])}),
                         MODES)
        q = jp.solve_critical_point(model, "divergence", float(state["point"].speed))
        if bool(q.converged):
            state["point"] = q
        value = -float(q.speed) / v0
        counter.add(1, value)
        return value

    r = scipy.optimize.minimize(f, np.zeros(2), method="Nelder-Mead",
                                bounds=[BOUNDS["c20"], BOUNDS["c40"]],
                                options={"xatol": 1e-6, "fatol": 1e-10, "maxfev": 400,
                                         "initial_simplex": [[0, 0], [0.1, 0], [0, 0.05]]})
    return counter, r


def main():
    out = output_dir()
    point = start_point()
    v0 = float(point.speed)
    runs = {}
    for name, fn in (("optax, exact gradient", run_exact),
                     ("optax, central differences", run_fd),
                     ("Nelder-Mead (SciPy)", run_nelder_mead)):
        fn(point, v0)  # warm-up: compile every program it uses
        runs[name] = fn(point, v0)
        print(f"{name}: {runs[name][0].solves} solves, "
              f"{runs[name][0].trace[-1][1]:.2f} s, best V = "
              f"{-min(v for _, _, v in runs[name][0].trace) * v0:.6f} m/s")
    best = min(min(v for _, _, v in c.trace) for c, _ in runs.values())
    rows = []
    for name, (counter, r) in runs.items():
        row = {"method": name, "solves_total": counter.solves,
               "seconds_total": counter.trace[-1][1],
               "best_speed": -min(v for _, _, v in counter.trace) * v0}
        if hasattr(r, "params"):
            row["params"] = {k: float(v) for k, v in r.params.items()}
        else:
            row["params"] = {"c20": float(r.x[0]), "c40": float(r.x[1])}
        for tol in (1e-4, 1e-6):
            n, t = counter.reach(best * (1 - tol))  # best < 0: within tol of it
            row[f"solves_to_{tol:g}"] = n
            row[f"seconds_to_{tol:g}"] = t
        rows.append(row)
    # The answers agree: every method's best within 1e-4 of the best.
    for row in rows:
        assert abs(row["best_speed"] / (-best * v0) - 1) < 1e-4, row
    result = {"problem": __doc__.split("\n\n")[1], "v0": v0, "best_speed": -best * v0,
              "rows": rows}
    (out / "optimize.json").write_text(json.dumps(result, indent=1))
    lines = ["# Flutter-margin optimization: exact gradients vs finite differences vs "
             "Nelder-Mead", "",
             f"Maximise the first divergence speed of the seed plate in water over the "
             f"thickness shape `(c20, c40)` at fixed mass (Ns = 3, N1 = 5): from "
             f"{v0:.4f} m/s (uniform) to {-best * v0:.4f} m/s. Solves: Newton solves of "
             "the critical point (one model build each); times warm, under the load of "
             "a shared 2-core machine.", "",
             "| method | solves to 1e-4 | s to 1e-4 | solves to 1e-6 | s to 1e-6 | solves "
             "total | s total | c20, c40 |", "|---|---:|---:|---:|---:|---:|---:|---|"]
    for row in rows:
        def fmt(x, spec):
            return "not reached" if x is None else format(x, spec)
        lines.append(
            f"| {row['method']} | {fmt(row['solves_to_0.0001'], 'd')} | "
            f"{fmt(row['seconds_to_0.0001'], '.2f')} | {fmt(row['solves_to_1e-06'], 'd')} | "
            f"{fmt(row['seconds_to_1e-06'], '.2f')} | {row['solves_total']} | "
            f"{row['seconds_total']:.2f} | {row['params']['c20']:.4f}, "
            f"{row['params']['c40']:.4f} |")
    lines += ["", "The exact-gradient solves also run one adjoint each (the implicit "
              "derivative); a finite-difference step costs four more solves. Recorded with "
              "`python benchmarks/bench_optimize.py --record`."]
    (out / "optimize.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
