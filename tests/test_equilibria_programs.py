"""Buckled states and their continuation dispatch no eager JAX operations: the
divergence eigenproblem, the normal form's start, the continuation and the
sampling run as a few compiled programs plus NumPy on the host (an eager
operation would be one more compiled XLA program per shape on a cold start, and
one more lowering on every warm one), compiled once whatever the speeds and the
sign; and the batched stability counts of a branch are the per-point ones."""

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import jaxplate as jp
from jaxplate._analyses.continuation import AbstractContinuationProblem
from jaxplate._analyses.equilibria import EquilibriumProblem

# The compiled programs `equilibrium_branch` calls (its own, the continuation's and
# the eigenvalue sweep's); an eagerly dispatched operation would show up under its
# own name (`multiply`, `convert_element_type`, `dynamic_slice`, `stage`, ...).
COMPILED = {
    "_divergence_modes", "_normal_form_terms", "_run", "_correct", "_tangent",
    "_correct_at", "_tangent_at", "_point_at", "_sweep",
    "_transfer",  # a host scalar's transfer (`_custom_types.to_device`), once per dtype
}

# In a fresh process (nothing compiled yet, so every program is lowered once and
# seen): the programs lowered by the first branch, outside any trace (programs
# lowered or constants folded while another program is traced are not eager
# dispatches), then every program lowered by branches at other speeds and of the
# other sign.
SCRIPT = textwrap.dedent(
    """
    import json, traceback
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.monitoring
    names = []

    def lowered(event, seconds, fun_name="?", **kwargs):
        # JAX reports each program lowered to a module (`jit(name)`), once lowered;
        # one lowered while a program is traced (JAX's tracing functions are on the
        # stack) is part of that trace, not an eager dispatch.
        if event == "/jax/core/compile/jaxpr_to_mlir_module_duration":
            traced = any(f.name.startswith("trace_to_jaxpr")
                         for f in traceback.extract_stack())
            names.append((fun_name[4:-1] if fun_name.startswith("jit(") else fun_name,
                          traced))

    jax.monitoring.register_event_duration_secs_listener(lowered)
    import numpy as np
    import jaxplate as jp

    plate = jp.Plate()
    linear = jp.linear_model(plate, jp.PotentialFlow(circulation_modes=6), 2)
    rom = jp.reduced_model(linear, jp.vonkarman_terms(plate, 2, method="dense"))
    vd = float(rom.linear.divergence_speeds()[0])
    names.clear()
    first = jp.equilibrium_branch(rom, vd * (1 + np.array([0.01, 0.1, 0.3])), v_min=0.5 * vd)
    out = {"first": names[:], "converged": first.converged.tolist()}
    names.clear()
    second = jp.equilibrium_branch(rom, vd * (1 + np.linspace(0.02, 0.5, 7)), sign=-1,
                                   v_min=0.5 * vd)
    third = jp.equilibrium_branch(rom)
    out["later"] = names[:]
    out["converged"] += second.converged.tolist() + third.converged.tolist()
    print(json.dumps(out))
    """
)


@pytest.fixture(scope="module")
def lowered():
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                          check=True, env={"JAXPLATE_NO_CACHE": "1", "PATH": ""})
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    # The count is not vacuous: JAX reported the programs it lowered.
    assert data["first"], "jax.monitoring reported no lowered program"
    return data


def test_branches_dispatch_no_eager_operation(lowered):
    assert all(lowered["converged"])
    top = [name for name, traced in lowered["first"] if not traced]
    # Not vacuous: the branch's own programs are seen.
    assert {"_normal_form_terms", "_run", "_correct_at"} <= set(top)
    assert set(top) <= COMPILED, sorted(set(top) - COMPILED)
    # Each program once (the eigen sweep once per chunk width: `stability._CHUNK`,
    # `_SMALL_CHUNK`), and none again for other speeds, the other sign or the
    # default samples.
    counts = {name: top.count(name) for name in top}
    assert counts.pop("_sweep", 0) <= 2 and set(counts.values()) == {1}
    assert lowered["later"] == []


class _CountingPitchfork(AbstractContinuationProblem):
    """`u' = p u - u^3`, with the default `stability_batch`."""

    def residual(self, u, p, args):
        return p * u - u**3

    def stability(self, u, p):
        return int(float(p - 3 * u[0] ** 2) > 0), 0


def test_batched_stability_counts_are_the_per_point_ones():
    plate = jp.Plate()
    linear = jp.linear_model(plate, jp.PotentialFlow(circulation_modes=6), 2)
    rom = jp.reduced_model(linear, jp.vonkarman_terms(plate, 2, method="dense"))
    vd = float(linear.divergence_speeds()[0])
    branch = jp.equilibrium_branch(rom, v_min=0.5 * vd)
    problem = EquilibriumProblem(rom)
    # The flat state past divergence (one real unstable eigenvalue) next to the
    # branch's buckled states (stable): both counts occur.
    us = np.concatenate([np.zeros((1, rom.size)), branch.branch.states])
    ps = np.concatenate([[1.2 * vd], branch.branch.parameter])
    batched = problem.stability_batch(us, ps)
    single = [problem.stability(u, p) for u, p in zip(us, ps)]
    assert batched == single
    assert batched[0] == (1, 0) and all(c == (0, 0) for c in batched[1:])
    # The branch's stored counts are these.
    assert branch.branch.real_unstable.tolist() == [c[0] for c in single[1:]]
    assert problem.stability_batch(us[:0], ps[:0]) == []
    # The default: one `stability` call per point.
    toy = _CountingPitchfork()
    pts = np.array([[0.0], [0.5], [1.0]])
    assert toy.stability_batch(pts, np.array([1.0, 1.0, 1.0])) == [(1, 0), (1, 0), (0, 0)]
