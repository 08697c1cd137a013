"""Which eagerly dispatched JAX operations a first call still compiles.

On a cold start every eager JAX operation on concrete values (an `integer_pow`, a
`multiply`, `jnp.asarray` of a NumPy array without `dtype=`) compiles an XLA program
of its own, 10-60 ms each on this machine; jaxplate's own programs have names that
start with `_`. This script runs the first calls of common workflows in one fresh
process (the README's piston panel: model, `critical_points`, `limit_cycle`,
`hopf_manifold`, `simulate`; the seed plate in water: `critical_points`) with
`jax_log_compiles` on, and lists every eager compile with the library lines that
called it, and the total compile time of eager operations against jaxplate's own
programs. A diagnostic, not a benchmark: the times are those of one process.
The table is printed and written to `survey_eager.md` (a scratch folder; with
`--record`, `benchmarks/results/`).

Run: python benchmarks/survey_eager.py [--record]
"""

import collections
import logging
import traceback

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _output import output_dir  # noqa: E402

import jaxplate as jp  # noqa: E402

RECORDS = []


class _Compiles(logging.Handler):
    def emit(self, record):
        message = record.getMessage()
        if not message.startswith("Finished XLA compilation of jit("):
            return
        name = message.split("jit(", 1)[1].split(")", 1)[0]
        seconds = float(message.rsplit(" in ", 1)[1].split()[0])
        where = [f"{f.filename.split('jaxplate/')[-1]}:{f.lineno}:{f.name}"
                 for f in traceback.extract_stack()
                 if "/jaxplate/" in f.filename and "/benchmarks/" not in f.filename]
        RECORDS.append((WORKFLOW[0], name, seconds, where[-3:]))


WORKFLOW = ["import"]


def workflows():
    plate = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
    air = jp.PistonTheory(mach=2.0, rho=0.54)
    WORKFLOW[0] = "piston: model"
    rom = jp.build(jp.Design(plate=plate, fluid=air), 2, nonlinear=True)
    WORKFLOW[0] = "piston: critical_points"
    cps = jp.critical_points(rom.linear, float(air.speed_for_lambda(plate, 900.0)), num=41)
    hopf = next(p for _, p in cps if p is not None and p.kind == "hopf" and bool(p.converged))
    speed = 1.02 * float(hopf.speed)
    WORKFLOW[0] = "piston: limit_cycle"
    float(jp.limit_cycle(rom, speed).max_deflection)
    WORKFLOW[0] = "piston: hopf_manifold"
    manifold = jp.hopf_manifold(rom, hopf, order=5)
    manifold.max_deflection(1.2 * manifold.lambda_cr)
    WORKFLOW[0] = "piston: simulate"
    np.asarray(jp.simulate(rom, speed, np.full(rom.size, 1e-4), np.zeros(rom.size), 0.05).theta)
    WORKFLOW[0] = "water: critical_points"
    water = jp.linear_model(jp.Plate(), jp.PotentialFlow(), 3)
    [bool(p.converged) for _, p in jp.critical_points(water, num=41) if p is not None]


def main():
    out = output_dir()
    logger = logging.getLogger("jax")
    logger.addHandler(_Compiles())
    logger.setLevel(logging.DEBUG)
    logger.propagate = False
    jax.config.update("jax_log_compiles", True)
    workflows()
    totals = collections.defaultdict(float)
    lines = ["# Eager operations compiled by first calls", "",
             "| workflow | operation | s | called from |", "|---|---|---:|---|"]
    for workflow, name, seconds, where in RECORDS:
        own = name.startswith("_")
        totals[(workflow, "programs" if own else "eager")] += seconds
        if not own:
            lines.append(f"| {workflow} | {name} | {seconds:.3f} | "
                         f"{' <- '.join(reversed(where))} |")
    lines += ["", "| workflow | eager s | jaxplate's programs s |", "|---|---:|---:|"]
    for workflow in dict.fromkeys(w for w, *_ in RECORDS):
        lines.append(f"| {workflow} | {totals[workflow, 'eager']:.3f} | "
                     f"{totals[workflow, 'programs']:.3f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    (out / "survey_eager.md").write_text(text)


if __name__ == "__main__":
    main()
