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


def elasticities(point: CriticalPoint, design: Design, modes: int) -> dict:
    """`dV/dp` and the elasticities `(dV/dp) (p / V)` of a critical speed.

    One reverse-mode pass gives the derivative in every parameter of
    `design.parameters()`.

    **Arguments:** as `critical_speed_function`.

    **Returns:** dict `{name: {"value", "derivative", "elasticity"}}` over the
    names of `design.parameters()`; elasticity is None where the parameter is
    zero.
    """
    f = critical_speed_function(point, design, modes)
    # Compiled as a whole (measured 6.5 s against 9.6 s eager for the seed's
    # Ns = 4, N1 = 16 flutter point; 0.7 s against 1.5 s when repeated).
    v, grads = eqx.filter_jit(eqx.filter_value_and_grad(f))(design)
    v = float(v)
    derivatives = grads.parameters()
    out = {}
    for k, p in design.parameters().items():
        # + 0.0: an exactly vanishing derivative (the plate density for divergence)
        # may come out as -0.0 depending on the order of operations; report it as 0.
        g = float(derivatives[k]) + 0.0
        p = float(p)
        out[k] = {"value": p, "derivative": g, "elasticity": g * p / v if p != 0 else None}
    return out


__all__ = ["critical_speed_function", "elasticities"]
