"""Flutter-margin optimization: `jaxplate.optimize` (its default projected quasi-Newton
method) on exact gradients against the same loop on central finite-difference
gradients, against adam (optax) on exact gradients, and against SciPy Nelder-Mead.

The problem: the seed's steel plate in water (potential flow, Ns = 3, N1 = 5) with a
thickness varying along the flow at fixed mass, `h = h0 (1 + c20 P2(s) + c40 P4(s))`
(`jaxplate.VariableThicknessPlate`, `s = 2x/a - 1`), `c20` in [-0.6, 0.6], `c40` in
[-0.3, 0.3]; maximise the first divergence speed, followed by Newton from the last
iterate's point (`jaxplate.critical_speeds`). The optimum has `c20` at its bound and
`c40` inside.

1. `jaxplate.optimize` with its default (projected quasi-Newton, backtracking line
   search) on `jaxplate.critical_speeds`: one solve and one adjoint (implicit
   differentiation) per evaluation, line-search trials included.
2. The same loop with the gradient by central differences (step 1e-6 in each
   coefficient): one solve and `2 n` more per evaluation.
3. The same loop with `optimizer=optax.adam(0.05)` (the previous default) on exact
   gradients.
4. SciPy Nelder-Mead with the same bounds, on the same warm-started solves.

Each method runs until its own stopping rule (or its evaluation cap); reported are
the number of Newton solves (model builds) and the wall time until the objective
is within `1e-4` and `1e-6` (relative) of the best value any of them found. Warm:
each method runs once before it is timed (compilation excluded).

A second problem frees six coefficients (`c20, c40, c02, c04, c22, c60`, each in
[-0.15, 0.15]), where a finite-difference gradient costs 12 extra solves and the
simplex has seven vertices.

Run: python benchmarks/bench_optimize.py [--record]   (a few minutes on 2 cores)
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
from jaxplate._solution import result_name  # noqa: E402

MODES = 3
WATER = jp.PotentialFlow(rho=1000.0, circulation_modes=5)
BASE = jp.Plate(h=0.02)
#: Problems: the Legendre degrees (k in x, l in y) of the free coefficients, bounds.
PROBLEMS = {
    "2 coefficients": {"c20": (-0.6, 0.6), "c40": (-0.3, 0.3)},
    "6 coefficients": {"c20": (-0.15, 0.15), "c40": (-0.15, 0.15), "c02": (-0.15, 0.15),
                       "c04": (-0.15, 0.15), "c22": (-0.15, 0.15), "c60": (-0.15, 0.15)},
}
BOUNDS = PROBLEMS["2 coefficients"]
LR = 0.05
MAX_STEPS = 80


def design_fn(p):
    """`VariableThicknessPlate` with coefficients `c_kl` named `"ckl"` (others 0)."""
    names = list(p)
    z = 0.0 * p[names[0]]
    coefficients = [[z] * 5 for _ in range(7)]
    for name in names:
        coefficients[int(name[1])][int(name[2])] = p[name]
    coefficients = jnp.stack([jnp.stack(row) for row in coefficients])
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


def zeros():
    return {k: jnp.asarray(0.0) for k in BOUNDS}


def start_point():
    model = jp.build(design_fn(zeros()), MODES)
    return jp.solve_critical_point(model, "divergence", float(model.divergence_speeds()[0]))


def run_exact(point, v0, optimizer=None):
    counter = Counter()
    p0 = zeros()

    def fn(params, state):
        cs = jp.critical_speeds(design_fn(params), MODES, state, v_ref=v0)
        counter.add(1, -jax.lax.stop_gradient(cs.minimum) / v0)
        return jp.Evaluation(-cs.ks / v0, state=cs.candidates, info={"v": cs.minimum})

    r = jp.optimize(fn, p0, bounds=BOUNDS, state=(point,), optimizer=optimizer,
                    max_steps=MAX_STEPS, progress=False)
    return counter, r


def run_adam(point, v0):
    return run_exact(point, v0, optax.adam(LR))


def run_fd(point, v0, eps=1e-6):
    """The same loop; the gradient of V by central differences (custom VJP)."""
    counter = Counter()
    state = {"point": point}
    p0 = zeros()
    names = list(BOUNDS)

    def solve(c, p):
        model = jp.build(design_fn({k: jnp.asarray(x) for k, x in zip(names, c)}), MODES)
        return jp.solve_critical_point(model, "divergence", float(p.speed))

    @jax.custom_vjp
    def speed(c):
        return jnp.asarray(float(solve(np.asarray(c, float), state["point"]).speed))

    def fwd(c):
        c = np.asarray(c, float)
        q = solve(c, state["point"])
        state["point"] = q
        grad = []
        for k in range(c.size):
            e = np.zeros(c.size)
            e[k] = eps
            hi = float(solve(c + e, q).speed)
            lo = float(solve(c - e, q).speed)
            grad.append((hi - lo) / (2 * eps))
        counter.add(1 + 2 * c.size, -float(q.speed) / v0)
        return jnp.asarray(float(q.speed)), jnp.asarray(grad)

    def bwd(grad, g):
        return (g * grad,)

    speed.defvjp(fwd, bwd)

    def fn(params, _):
        v = speed(jnp.stack([params[k] for k in names]))
        return jp.Evaluation(-v / v0)

    r = jp.optimize(fn, p0, bounds=BOUNDS, max_steps=MAX_STEPS, progress=False)
    return counter, r


def run_nelder_mead(point, v0):
    counter = Counter()
    state = {"point": point}

    names = list(BOUNDS)

    def f(c):
        model = jp.build(design_fn({k: jnp.asarray(x) for k, x in zip(names, c)}), MODES)
        q = jp.solve_critical_point(model, "divergence", float(state["point"].speed))
        if bool(q.converged):
            state["point"] = q
        value = -float(q.speed) / v0
        counter.add(1, value)
        return value

    n = len(names)
    simplex = np.vstack([np.zeros(n), np.diag([BOUNDS[k][1] / 6 for k in names])])
    r = scipy.optimize.minimize(f, np.zeros(n), method="Nelder-Mead",
                                bounds=[BOUNDS[k] for k in names],
                                options={"xatol": 1e-6, "fatol": 1e-10, "maxfev": 300 * n,
                                         "adaptive": n > 2, "initial_simplex": simplex})
    return counter, r


def run_problem(name):
    global BOUNDS
    BOUNDS = PROBLEMS[name]
    point = start_point()
    v0 = float(point.speed)
    runs = {}
    for method, fn in (("quasi-Newton, exact gradient", run_exact),
                       ("quasi-Newton, central differences", run_fd),
                       ("adam 0.05, exact gradient", run_adam),
                       ("Nelder-Mead (SciPy)", run_nelder_mead)):
        fn(point, v0)  # warm-up: compile every program it uses
        runs[method] = fn(point, v0)
        print(f"{name}, {method}: {runs[method][0].solves} solves, "
              f"{runs[method][0].trace[-1][1]:.2f} s, best V = "
              f"{-min(v for _, _, v in runs[method][0].trace) * v0:.6f} m/s")
    best = min(min(v for _, _, v in c.trace) for c, _ in runs.values())
    rows = []
    for method, (counter, r) in runs.items():
        row = {"problem": name, "method": method, "solves_total": counter.solves,
               "seconds_total": counter.trace[-1][1],
               "best_speed": -min(v for _, _, v in counter.trace) * v0}
        if hasattr(r, "params"):
            row["params"] = {k: float(v) for k, v in r.params.items()}
            row["result"] = result_name(r.result)
            row["evaluations"] = r.num_evaluations
        else:
            row["params"] = {k: float(x) for k, x in zip(BOUNDS, r.x)}
            row["message"] = str(r.message)
        for tol in (1e-4, 1e-6):
            n, t = counter.reach(best * (1 - tol))  # best < 0: within tol of it
            row[f"solves_to_{tol:g}"] = n
            row[f"seconds_to_{tol:g}"] = t
        rows.append(row)
    return v0, -best * v0, rows


def main():
    out = output_dir()
    results = {name: run_problem(name) for name in PROBLEMS}
    lines = ["# Flutter-margin optimization: exact gradients vs finite differences vs "
             "Nelder-Mead", "",
             "Maximise the first divergence speed of the seed plate in water over the "
             "thickness shape at fixed mass (`VariableThicknessPlate` coefficients `c_kl`, "
             "Ns = 3, N1 = 5). Solves: Newton solves of the critical point (one model "
             "build each); times warm, under the load of a shared 2-core machine; "
             "`1e-4`, `1e-6`: the objective within that relative distance of the best "
             "value any method found.", ""]
    for name, (v0, best, rows) in results.items():
        lines += [f"## {name} ({', '.join(PROBLEMS[name])}): {v0:.4f} -> {best:.4f} m/s", "",
                  "| method | solves to 1e-4 | s to 1e-4 | solves to 1e-6 | s to 1e-6 | "
                  "solves total | s total | best V [m/s] | stopped |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
        for row in rows:
            def fmt(x, spec):
                return "not reached" if x is None else format(x, spec)
            lines.append(
                f"| {row['method']} | {fmt(row['solves_to_0.0001'], 'd')} | "
                f"{fmt(row['seconds_to_0.0001'], '.2f')} | "
                f"{fmt(row['solves_to_1e-06'], 'd')} | "
                f"{fmt(row['seconds_to_1e-06'], '.2f')} | {row['solves_total']} | "
                f"{row['seconds_total']:.2f} | {row['best_speed']:.4f} | "
                f"{row.get('result', 'SciPy: ' + row.get('message', ''))} |")
        lines.append("")
    lines += ["The exact-gradient solves also run one adjoint each (the implicit "
              "derivative, compiled); a finite-difference evaluation costs `2 n` more "
              "solves. Stopped: the optimizer's result (`successful`: its stopping rule, "
              "projected gradient <= 1e-4 in scaled variables; `max_steps_reached`: "
              f"{MAX_STEPS} evaluations). "
              "Recorded with `python benchmarks/bench_optimize.py --record`."]
    (out / "optimize.json").write_text(json.dumps(
        {name: {"v0": v0, "best_speed": best, "rows": rows}
         for name, (v0, best, rows) in results.items()}, indent=1))
    (out / "optimize.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
