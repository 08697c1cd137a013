"""Sensitivities of critical speeds to every physical parameter of a `Design`.

A critical speed is a function of the design through the model's matrices and the
defining system it solves; `jax.grad` differentiates it exactly, by implicit
differentiation of the Newton solution (`optx.ImplicitAdjoint`) and reverse-mode
autodiff of the fluid and structural matrices; the kernel integrals depend on one
scalar, the aspect ratio, and carry a forward-mode rule in it
(`jaxplate._physics.kernels`), so reverse mode never transposes the quadrature. The derivative
is a `Design` of derivatives, one per array leaf.
"""

import equinox as eqx
import numpy as np

from .. import _program_store
from .._models.design import Design, build
from .critical import CriticalPoint, solve_critical_point


def _check(point, design: Design) -> None:
    if not isinstance(point, CriticalPoint):
        raise ValueError(
            f"`point` must be a CriticalPoint (from solve_critical_point or "
            f"critical_points), got {type(point).__name__}."
        )
    if not isinstance(design, Design):
        raise ValueError(
            f"`design` must be the jaxplate.Design the point was computed for, got "
            f"{type(design).__name__}."
        )


def critical_speed_function(point: CriticalPoint, design: Design, modes: int):
    """`f(design) -> speed` (m/s) of the critical point of kind `point.kind`.

    The Newton solve starts from `point` each time, so `f` is accurate near the
    design `point` was found at. `jax.grad(f)(design)` (or `eqx.filter_grad`)
    gives a `Design` of derivatives (`.parameters()` names them); `jax.vmap(f)`
    maps over a stacked batch of designs; `jax.jacfwd` applies too.

    **Arguments:** `point` (a converged `CriticalPoint`), `design` (the `Design` it
    was computed for), `modes` (`Ns`, as the model of `point`).

    **Returns:** the function `f`.

    **Raises:** `ValueError` if `point` or `design` has the wrong type.
    """
    _check(point, design)
    v0 = float(point.speed)
    w0 = float(point.frequency)
    kind = point.kind

    def f(d: Design):
        return solve_critical_point(build(d, modes), kind, v0, w0 if w0 > 0 else 0.0).speed

    return f


@_program_store.stored
def _speed_and_gradient(design: Design, modes, kind: str, v0, w0):
    def speed(d):
        return solve_critical_point(build(d, modes), kind, v0, w0).speed

    return eqx.filter_value_and_grad(speed)(design)


def speed_and_gradient(point: CriticalPoint, design: Design, modes: int):
    """`V` and `dV/d(design)` (a `Design` of derivatives) of the critical point of
    kind `point.kind` near `point`: `jax.grad` of `critical_speed_function`, as one
    compiled program (the model's assembly, the Newton solve from `point` and its
    implicit adjoint, the reverse pass through the assembly)."""
    _check(point, design)
    w0 = float(point.frequency)
    return _speed_and_gradient(design, modes, point.kind, np.asarray(float(point.speed)),
                               np.asarray(w0 if w0 > 0 else 0.0))


def elasticities(point: CriticalPoint, design: Design, modes: int) -> dict:
    """`dV/dp` and the elasticities `(dV/dp) (p / V)` of a critical speed.

    One reverse-mode pass (`speed_and_gradient`) gives the derivative in every
    parameter of `design.parameters()`:
    `jax.grad(critical_speed_function(point, design, modes))(design)`.

    **Arguments:** as `critical_speed_function`.

    **Returns:** dict `{name: {"value", "derivative", "elasticity"}}` over the
    names of `design.parameters()`; elasticity is None where the parameter is
    zero.
    """
    v, grads = speed_and_gradient(point, design, modes)
    v = float(v)
    derivatives = grads.parameters()
    out = {}
    for k, p in design.parameters().items():
        g = float(derivatives[k])
        p = float(p)
        out[k] = {"value": p, "derivative": g, "elasticity": g * p / v if p != 0 else None}
    return out


__all__ = ["critical_speed_function", "elasticities", "speed_and_gradient"]
