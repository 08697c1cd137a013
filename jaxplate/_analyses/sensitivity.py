"""Sensitivities of critical speeds to every physical parameter.

A critical speed is a function of the parameters through the model's matrices
and the defining system it solves; `jax.jacrev` differentiates it exactly, by
implicit differentiation of the Newton solution (`optx.ImplicitAdjoint`) and
reverse-mode autodiff of the kernel integrals, fluid and structural matrices.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from .._custom_types import as_real
from .._models.linear import linear_model
from .._physics.plate import Plate
from .critical import CriticalPoint, solve_critical_point

PLATE_PARAMETERS = ("h", "a", "b", "E", "nu", "rho")


def parameters_of(plate: Plate, fluid=None, *, damping_ratio=None, inplane_loads=None) -> dict:
    """The parameter dict `critical_speed_function` differentiates: plate fields,
    `rho_fluid` (if a fluid), `damping_ratio` and `Nx`, `Ny` (if given)."""
    params = {k: as_real(getattr(plate, k)) for k in PLATE_PARAMETERS}
    if fluid is not None:
        params["rho_fluid"] = as_real(fluid.rho)
    if damping_ratio is not None:
        params["damping_ratio"] = as_real(damping_ratio)
    if inplane_loads is not None:
        params["Nx"], params["Ny"] = (as_real(x) for x in inplane_loads)
    return params


def critical_speed_function(point: CriticalPoint, fluid, modes: int, **fixed):
    """`f(params) -> speed` (m/s) for the critical point of kind `point.kind`.

    The Newton solve starts from `point` each time, so `f` is accurate near the
    parameters `point` was found at; `jax.grad`, `jax.jacrev`, `jax.jacfwd` and
    `jax.vmap` (over parameter grids) apply.

    **Arguments:** `point` (a converged `CriticalPoint`), `fluid` (the fluid model
    the point was computed with, or None), `modes` (`Ns`), and any fixed
    `linear_model` keyword (e.g. `rayleigh`).
    """
    v0 = float(point.speed)
    w0 = float(point.frequency)

    def f(params):
        plate = Plate(**{k: params[k] for k in PLATE_PARAMETERS})
        fl = fluid
        if fluid is not None and "rho_fluid" in params:
            fl = eqx.tree_at(lambda x: x.rho, fluid, params["rho_fluid"])
        kwargs = dict(fixed)
        if "damping_ratio" in params:
            kwargs["damping_ratios"] = params["damping_ratio"]
        if "Nx" in params:
            kwargs["inplane_loads"] = (params["Nx"], params["Ny"])
        model = linear_model(plate, fl, modes, **kwargs)
        return solve_critical_point(model, point.kind, v0, w0 if w0 > 0 else 0.0).speed

    return f


def elasticities(point: CriticalPoint, params: dict, fluid, modes: int, **fixed) -> dict:
    """`dV/dp` and the elasticities `(dV/dp) (p / V)` of a critical speed.

    **Returns:** dict `{name: {"value", "derivative", "elasticity"}}`; elasticity
    is None where the parameter is zero.
    """
    f = critical_speed_function(point, fluid, modes, **fixed)
    # Compiled as a whole (measured 6.5 s against 9.6 s eager for the seed's
    # Ns = 4, N1 = 16 flutter point; 0.7 s against 1.5 s when repeated).
    v, grads = jax.jit(jax.value_and_grad(f))(params)
    v = float(v)
    out = {}
    for k, p in params.items():
        g = float(grads[k])
        p = float(p)
        out[k] = {"value": p, "derivative": g, "elasticity": g * p / v if p != 0 else None}
    return out


def finite_difference(f, params: dict, name: str, rel_step: float = 1e-6, abs_step=None):
    """Central finite difference of `f` in `params[name]` (for checks)."""
    p = float(params[name])
    h = abs_step if abs_step is not None else rel_step * max(abs(p), 1e-300)
    up = {**params, name: jnp.asarray(p + h)}
    dn = {**params, name: jnp.asarray(p - h)}
    return (float(f(up)) - float(f(dn))) / (2 * h)


__all__ = ["critical_speed_function", "elasticities", "finite_difference", "parameters_of"]
