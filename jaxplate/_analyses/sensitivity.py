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
import jax
import jax.numpy as jnp

from .._models.design import Design, build
from .critical import (
    CriticalPoint,
    _borders,
    _Residual,
    _scalar,
    _Scaled,
    solve_critical_point,
)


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


@eqx.filter_jit
def _system_adjoint(fn: _Residual, scaled: _Scaled, p0):
    """Speed and `dV/d(scaled system)` at the root `y = (p0, 1)` (or `(1,)`).

    `V = |y_V| v_scale` with `R(y, system) = 0`: by the implicit function theorem
    `dV/dsystem = -v_scale sign(y_V) lam . dR/dsystem`, `J_y^T lam = e_V`. The
    borders are those `solve_critical_point` takes at this start.
    """
    one = jnp.ones((), scaled.system.mass_inv.dtype)
    y = jnp.stack([one]) if fn.kind == "divergence" else jnp.stack([p0 * one, one])
    b, c = _borders(fn.kind, y, scaled)
    jac = jax.jacfwd(fn)(y, (scaled, b, c))
    index = y.shape[0] - 1  # the speed is the last unknown
    lam = jnp.linalg.solve(jac.T, jnp.zeros_like(y).at[index].set(1.0))
    weights = -scaled.v_scale * jnp.sign(y[index]) * lam
    _, vjp = eqx.filter_vjp(lambda s: fn(y, (s, b, c)), scaled)
    (cotangent,) = vjp(weights)
    return jnp.abs(y[index]) * scaled.v_scale, cotangent


@eqx.filter_jit
def _design_adjoint(design: Design, modes: int, v_scale, cotangent):
    """Pull a cotangent of the scaled system back to the design (one compiled
    program for every kind of critical point). Without the assembly's run-time
    checks: `_speed_gradient` has built the model of the same design (checked)
    first, and a host callback would keep the program out of the persistent
    compilation cache."""

    def scaled(d):
        return _Scaled(build(d, modes, runtime_checks=False).system(), v_scale)

    _, vjp = eqx.filter_vjp(scaled, design)
    (grads,) = vjp(cotangent)
    return grads


def _speed_gradient(point: CriticalPoint, design: Design, modes: int):
    """`dV/d(design)` at `point` by the adjoint of its defining system.

    The same defining system and speed scale as `critical_speed_function`, so the
    same derivative (implicit function theorem) at the converged point, which is
    the root: `y_V = 1` in units of the point's speed, `p = w / time_scale`.
    Compiled in two parts: the defining system's adjoint (small, one per kind) and
    one vector-Jacobian product of the model's assembly in the design (shared by
    every kind), instead of a traced Newton loop with its implicit adjoint for
    each kind. Free of host callbacks, both are kept by the persistent
    compilation cache.
    """
    system = build(design, modes).system()
    dtype = system.mass_inv.dtype
    v_scale = _scalar(float(point.speed), dtype)
    scaled = _Scaled(system, v_scale)
    p0 = float(point.frequency) / float(system.time_scale)
    if point.kind == "coalescence_flutter":
        p0 = p0**2
    v, cotangent = _system_adjoint(_Residual(point.kind), scaled, _scalar(p0, dtype))
    return v, _design_adjoint(design, modes, v_scale, cotangent)


def elasticities(point: CriticalPoint, design: Design, modes: int) -> dict:
    """`dV/dp` and the elasticities `(dV/dp) (p / V)` of a critical speed.

    One adjoint (reverse-mode) pass through the defining system gives the
    derivative in every parameter of `design.parameters()`; it equals
    `jax.grad(critical_speed_function(point, design, modes))(design)`.

    **Arguments:** as `critical_speed_function`.

    **Returns:** dict `{name: {"value", "derivative", "elasticity"}}` over the
    names of `design.parameters()`; elasticity is None where the parameter is
    zero.
    """
    _check(point, design)
    v, grads = _speed_gradient(point, design, modes)
    v = float(v)
    derivatives = grads.parameters()
    out = {}
    for k, p in design.parameters().items():
        g = float(derivatives[k])
        p = float(p)
        out[k] = {"value": p, "derivative": g, "elasticity": g * p / v if p != 0 else None}
    return out


__all__ = ["critical_speed_function", "elasticities"]
