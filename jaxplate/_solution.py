"""One vocabulary for results: solver outcomes and event kinds.

Every result Module of jaxplate carries a `result` from `RESULTS` (what happened
to the computation, with a message that says what to try) and names the events
it found with `EVENTS` (what happened to the plate). Both are
`equinox.Enumeration`s, as `optimistix.RESULTS` and `diffrax.RESULTS`: an item
is a JAX array under the hood, so it survives `jit` and `vmap`, and
`item.error_if(token, pred)` raises its message at run time.

Static metadata (the kind of a defining system or of a transition found on the
host) is held as the member's *name*, a plain string checked by `event_name`.
"""

import functools
import inspect

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._custom_types import to_device
from ._thresholds import ONSET_KINDS  # noqa: F401 (re-exported)


class RESULTS(eqx.Enumeration):
    """Outcomes of a jaxplate computation. `successful` has no message."""

    successful = ""
    max_steps_reached = (
        "The iteration reached its maximum number of steps without converging: start "
        "closer (a finer stability_map sweep, a smaller continuation step) or raise "
        "`max_steps`."
    )
    singular_jacobian = (
        "The Jacobian of the defining system is singular or not finite at the iterate: "
        "the point is degenerate (not transversal) or the start lies far from any root; "
        "start from a sweep transition."
    )
    nonfinite = (
        "A non-finite value (NaN or inf) appeared: check the inputs (speeds, thickness, "
        "loads) and that the plate is not buckled at rest."
    )
    no_crossing_in_range = (
        "No crossing of this kind lies in the speed range: widen the range (`v_max`) or "
        "check that the model has this kind of instability."
    )
    non_transversal = (
        "Converged, but the crossing is not transversal (the defining system is nearly "
        "singular at the solution): treat the speed and its derivatives with care."
    )
    spurious_root = (
        "Newton converged to a root of the defining system that is not the requested "
        "event (for example a zero frequency, which every divergence point satisfies, or "
        "a Hopf point at a negative speed, i.e. of the reversed flow): start from a sweep "
        "transition of this kind."
    )
    integration_failed = (
        "The time integration failed (too many steps or blow-up): the motion may grow "
        "without bound at this speed (check the stability map), or loosen the "
        "tolerances / raise `max_steps`."
    )
    step_size_too_small = (
        "Continuation stopped: the step size fell below its minimum after repeated "
        "corrector failures. Start closer to the branch or lower `ds_min`."
    )
    left_parameter_range = ""  # a continuation that ended at its parameter bound
    not_an_onset = (
        "Newton converged to a root of the defining system that is not an onset: the "
        "unstable count of the spectrum does not change across it (or, for coupled-mode "
        "flutter, no two eigenvalues collide on the axis there). Start from a "
        "stability_map transition of this kind, or use critical_points."
    )
    line_search_failed = (
        "The line search found no decrease, even along the gradient: the objective is at "
        "its rounding level (loosen `gtol`, or rescale the objective), not smooth at the "
        "iterate (a kink, such as the exact minimum of crossing critical speeds: use the "
        "KS aggregate), or not defined a short step away (a study's critical point "
        "disappears there: see its events; take smaller steps, `max_step`, or tighten "
        "the bounds)."
    )
    diverged = (
        "Newton's iterates diverged from this start (the residual grew without bound, "
        "or made no progress): start closer, e.g. a critical point from a stability_map "
        "transition of its kind, a periodic orbit from a nearer guess (a smaller "
        "continuation step)."
    )
    other_branch = (
        "Newton converged to a critical point on another branch: its mode shape does "
        "not match the one followed (two critical points are close). Take smaller "
        "design steps, or follow the other point too."
    )
    infeasible = (
        "The optimization ended with a constraint violated, and no step within the "
        "bounds reduces the violation (a local minimum of the violation): no feasible "
        "design was found. Relax the constraint (e.g. a lower operating speed or "
        "margin), widen the bounds, or start from another design."
    )


class EVENTS(eqx.Enumeration):
    """Kinds of events: changes of stability and bifurcations."""

    divergence = "a real eigenvalue through zero (static instability)"
    restabilisation = "a real eigenvalue back through zero (gyroscopic restabilisation)"
    coupled_mode_flutter = (
        "two imaginary pairs collide and leave the axis (Krein collision of a "
        "conservative gyroscopic system)"
    )
    flutter_end = "a complex unstable pair returns to the imaginary axis"
    hopf = "a complex pair crosses the imaginary axis (damped, non-conservative model)"
    hopf_end = "a complex pair crosses back into the stable half-plane"
    coalescence_flutter = (
        "two imaginary pairs coalesce and leave the axis (undamped non-conservative "
        "model, a non-semisimple double eigenvalue)"
    )
    real_to_complex = "two real unstable eigenvalues collide into a complex pair"
    complex_to_real = "a complex unstable pair splits into two real eigenvalues"
    fold = "a fold (limit point) of a branch: the parameter turns back"
    branch_point = "a branch point: another branch crosses this one"
    period_doubling = "a Floquet multiplier through -1"
    torus = "a complex pair of Floquet multipliers through the unit circle"
    other = "a change of the unstable counts of no recognised kind"


EVENT_NAMES = tuple(EVENTS._name_to_item)


def event_name(name: str) -> str:
    """`name` checked to be a member of `EVENTS` (for static kinds)."""
    if name not in EVENT_NAMES:
        raise ValueError(f"unknown event kind {name!r}; kinds are {list(EVENT_NAMES)}.")
    return name


def result_name(item) -> str:
    """The member name of a concrete `RESULTS` item (e.g. `"successful"`)."""
    value = int(np.asarray(item._value))
    for name, it in RESULTS._name_to_item.items():
        if int(np.asarray(it._value)) == value:
            return name
    raise ValueError(f"not a RESULTS item: {item!r}")


def is_successful(item, results=None):
    """`item == results.successful` (a boolean array; `results` default `RESULTS`, or
    another `eqx.Enumeration` such as `diffrax.RESULTS`), compared on the host for a
    concrete item: no program is compiled for it."""
    success = (RESULTS if results is None else results).successful
    if any(isinstance(v, jax.core.Tracer) for v in jax.tree.leaves(item)):
        return item == success
    return to_device(np.asarray(item._value) == np.asarray(success._value))


def result_message(item) -> str:
    """The message of a concrete `RESULTS` item (empty when successful)."""
    return RESULTS[item]


def raise_on_failure(out, result=None):
    """`out`, raising `result`'s message where it is neither `successful` nor
    `left_parameter_range` (`result` defaults to `out.result`): optimistix's
    `throw=True`, eagerly at once and under `jit` at run time (`eqx.error_if`)."""
    result = out.result if result is None else result
    ok = (result == RESULTS.successful) | (result == RESULTS.left_parameter_range)
    return result.error_if(out, ~jnp.asarray(ok))


def with_throw(fn):
    """Give a public solver optimistix's `throw=` keyword (default False: the result
    carries its `result` code; True: a failed solve raises its message)."""

    @functools.wraps(fn)
    def solver(*args, throw: bool = False, **kwargs):
        out = fn(*args, **kwargs)
        return raise_on_failure(out) if throw else out

    sig = inspect.signature(fn)
    params = list(sig.parameters.values())
    at = next((i for i, q in enumerate(params) if q.kind is q.VAR_KEYWORD), len(params))
    params.insert(at, inspect.Parameter("throw", inspect.Parameter.KEYWORD_ONLY,
                                        default=False, annotation=bool))
    solver.__signature__ = sig.replace(parameters=params)
    solver.__doc__ = (fn.__doc__ or "").rstrip() + (
        "\n\n    `throw` (keyword): as optimistix's; True raises the result's message when "
        "the solve\n    is not `successful` (default False: the result carries its code).\n")
    return solver
