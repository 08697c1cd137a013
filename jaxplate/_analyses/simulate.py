"""Time integration of the reduced model with diffrax."""

import diffrax
import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .. import _program_store
from .._custom_types import as_real
from .._models.reduced import ReducedModel
from .._solution import RESULTS, is_successful, result_name, with_throw
from .._validation import check_count, check_finite, check_positive, is_concrete


class Simulation(eqx.Module):
    """Saved states of a `simulate` run, in SI units.

    **Fields:** `ts` (s), `theta` (m, shape `(T, N)`), `theta_dot` (m/s), `z`
    (nondimensional states `(T, 2N)`), `speed` (m/s), `result` (a `jaxplate.RESULTS`
    item: `successful` or `integration_failed`), `solver_result` (diffrax's own code,
    for the details), `num_steps`, `num_rejected_steps`.
    """

    ts: Float[Array, " T"]
    theta: Float[Array, "T n"]
    theta_dot: Float[Array, "T n"]
    z: Float[Array, "T 2n"]
    speed: Float[Array, ""]
    result: RESULTS
    solver_result: diffrax.RESULTS
    num_steps: Int[Array, ""]
    num_rejected_steps: Int[Array, ""]

    @property
    def successful(self):
        return is_successful(self.result)

    def to_dict(self) -> dict:
        """Plain-Python form for JSON (concrete runs)."""
        return {
            "t": np.asarray(self.ts).tolist(), "theta": np.asarray(self.theta).tolist(),
            "theta_dot": np.asarray(self.theta_dot).tolist(), "speed": float(self.speed),
            "result": result_name(self.result), "num_steps": int(self.num_steps),
            "num_rejected_steps": int(self.num_rejected_steps),
        }


@_program_store.stored
def _simulate(model, speed, theta0, theta_dot0, duration, num_saves, solver, controller,
              max_steps, dt0) -> "Simulation":
    """The whole run as one program: the checks that also hold under jit / vmap, the
    integration in nondimensional time and state, the results in SI."""
    speed = eqx.error_if(speed, ~jnp.isfinite(speed), "`speed` must be finite (m/s).")
    z0 = model.from_si(theta0, theta_dot0)
    z0 = eqx.error_if(z0, ~jnp.all(jnp.isfinite(z0)),
                      "`theta0` and `theta_dot0` must be finite.")
    tau1 = duration * model.time_scale
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(model.frozen_vector_field(speed)), solver, t0=0.0, t1=tau1, dt0=dt0, y0=z0,
        saveat=diffrax.SaveAt(ts=jnp.linspace(0.0, tau1, num_saves)),
        stepsize_controller=controller, max_steps=max_steps, throw=False,
    )
    theta, theta_dot = model.to_si(sol.ys)
    return Simulation(
        ts=sol.ts / model.time_scale, theta=theta, theta_dot=theta_dot, z=sol.ys, speed=speed,
        result=RESULTS.where(sol.result == diffrax.RESULTS.successful, RESULTS.successful,
                             RESULTS.integration_failed),
        solver_result=sol.result, num_steps=sol.stats["num_steps"],
        num_rejected_steps=sol.stats["num_rejected_steps"],
    )


@with_throw
def simulate(
    model: ReducedModel, speed, theta0, theta_dot0, duration, *, num_saves: int = 1001,
    solver: diffrax.AbstractSolver | None = None,
    stepsize_controller: diffrax.AbstractStepSizeController | None = None, rtol: float = 1e-8,
    atol: float = 1e-10, max_steps: int = 1_000_000, dt0=None,
) -> Simulation:
    """Integrate the reduced model from `(theta0, theta_dot0)` for `duration` seconds.

    Integration runs in the nondimensional time `tau = omega_11 t` and state `z =
    (theta/h, theta'/(h omega_11))`; results come back in SI. `jax.vmap` over `speed`,
    `theta0` or `theta_dot0` works (one compile per shape).

    **Arguments:**

    - `model`: a `ReducedModel`.
    - `speed`: flow speed, m/s.
    - `theta0`, `theta_dot0`: initial modal amplitudes (m) and velocities (m/s),
      shape `(Ns^2,)`.
    - `duration`: end time, s.
    - `num_saves`: equally spaced saved times in `[0, duration]`.
    - `solver`: a diffrax solver (default `Dopri8()`, the fastest for the error at
      the default tolerance in `benchmarks/results/integration.md`).
    - `stepsize_controller`: default `PIDController(rtol, atol)` (tolerances on the
      nondimensional state, where unit amplitude is one thickness).
    - `max_steps`, `dt0`: passed to `diffrax.diffeqsolve`.

    **Returns:** a `Simulation`. A failed solve (too many steps, blow-up) is
    reported in `result`, not raised.

    **Raises:** `ValueError` for wrong shapes (a batch of initial states outside
    `jax.vmap` included), non-positive `duration`, `rtol` or `atol`, or `max_steps < 1`.
    """
    n = model.size
    theta0, theta_dot0 = as_real(theta0), as_real(theta_dot0)
    for name, x in (("theta0", theta0), ("theta_dot0", theta_dot0)):
        if x.shape != (n,):
            batch = " (several initial states: use jax.vmap)" if x.ndim > 1 else ""
            raise ValueError(
                f"`{name}` must have shape ({n},) (Ns^2 modal values), got "
                f"{x.shape}{batch}."
            )
        check_finite(name, x)
    check_positive("duration", duration, "s")
    if stepsize_controller is None:
        # The tolerances only build the default controller.
        check_positive("rtol", rtol)
        check_positive("atol", atol)
        stepsize_controller = diffrax.PIDController(rtol=rtol, atol=atol)
    if max_steps is not None:
        max_steps = check_count("max_steps", max_steps, "integration steps")
    check_finite("speed", speed)
    num_saves = check_count("num_saves", num_saves, "saved times")
    if is_concrete(speed) and jnp.ndim(speed) != 0:
        raise ValueError("`speed` must be a scalar; use jax.vmap for several speeds.")
    solver = diffrax.Dopri8() if solver is None else solver
    # The checks above see concrete values only; `_simulate`'s also hold under jit / vmap.
    return _simulate(model, as_real(speed), theta0, theta_dot0, as_real(duration), num_saves,
                     solver, stepsize_controller, max_steps, dt0)
