"""Branches of periodic orbits by pseudo-arclength continuation, through folds, with
Floquet multipliers and their bifurcations.

The unknowns are `u = (z0 without z0[k], T)`, the residual the shooting residual
(`shooting.py`). Stability is `shooting.floquet`'s counts (real, complex and negative
real multipliers not inside the unit circle), so a change is named by the multiplier
that moved: through `-1` a `period_doubling`, a complex pair a `torus`, through `+1`
a `branch_point` (at a fold the engine reports the `fold` too).
"""

from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._solution import result_message, result_name
from .continuation import AbstractContinuationProblem, continuation
from .periodic import PeriodicOrbit, periodic_orbit
from .shooting import Floquet, Flow, Shooting, floquet_at, floquet_tolerance


class PeriodicOrbitProblem(AbstractContinuationProblem):
    """Periodic orbits of `z' = vector_field(t, z, p)` as a problem in `p`.

    **Fields:** `vector_field` (autonomous, diffrax signature, `args` = the
    parameter), `section` (the index `k` of the phase condition `z0[k] = level`),
    `level`, `size` (state dimension), `rtol`, `atol` (integrator).
    """

    vector_field: Callable
    section: int = eqx.field(static=True)
    size: int = eqx.field(static=True)
    level: float = 0.0
    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-12)

    @property
    def shooting(self) -> Shooting:
        return Shooting(Flow(self.vector_field, float(self.rtol), float(self.atol)),
                        (self.section,), self.size)

    def _fixed(self, dtype):
        return jnp.stack([jnp.asarray(self.level, dtype)])

    def state(self, u) -> jnp.ndarray:
        """The initial state `z0` of the unknowns `u`."""
        return self.shooting.state(u, self._fixed(u.dtype))

    def residual(self, u, p, args):
        del args
        return self.shooting(u, (self._fixed(u.dtype), p))

    def linearise(self, x, args):
        del args
        jac, fl = self.shooting.linearise(x[:-1], self._fixed(x.dtype), x[-1],
                                          tol=floquet_tolerance(self.rtol))
        return jac, jnp.stack([fl.real_unstable, fl.complex_unstable, fl.negative_unstable])

    def floquet(self, u, p) -> Floquet:
        """The classified Floquet multipliers at `(u, p)` (`shooting.floquet`)."""
        u = np.asarray(u, float)
        return floquet_at(self.shooting, u, np.asarray([self.level], float),
                          np.asarray(p, float), tol=floquet_tolerance(self.rtol))

    def multipliers(self, u, p) -> np.ndarray:
        """Floquet multipliers at `(u, p)`, the trivial one (nearest 1) removed."""
        return np.asarray(self.floquet(u, p).nontrivial)

    def stability(self, u, p) -> tuple[int, int, int]:
        return self.floquet(u, p).counts()

    def stability_event(self, before, after, onset):
        del onset
        if after[1] != before[1]:
            return "torus"
        if after[2] != before[2]:
            return "period_doubling"
        return "branch_point"

    def initial_state(self, u) -> np.ndarray:
        """`state` of concrete unknowns `u`, on the host."""
        u = np.asarray(u, float)
        return np.insert(u[:-1], self.section, self.level)

    def orbit(self, u, p, num_saves: int = 129) -> PeriodicOrbit:
        """The `PeriodicOrbit` at a point `(u, p)` of the branch."""
        z0 = self.initial_state(u)
        return periodic_orbit(self.vector_field, z0, float(u[-1]), jnp.asarray(float(p)),
                              section=self.section, level=self.level, rtol=self.rtol,
                              atol=self.atol, num_saves=num_saves)


def continue_periodic_orbits(
    vector_field: Callable, orbit: PeriodicOrbit, p0: float, *, section: int, ds: float,
    p_min: float, p_max: float, direction: int = 1, max_points: int = 200,
    rtol: float = 1e-10, atol: float = 1e-12, **kwargs,
):
    """The branch of periodic orbits of `z' = vector_field(t, z, p)` through the
    converged `orbit` at `p0`, by pseudo-arclength continuation in `p` (through
    folds) with Floquet stability and its events.

    **Arguments:** `vector_field`; `orbit` (a `PeriodicOrbit` at `p0` whose
    `initial_state[section]` is the section level); `section`; `ds` (initial step
    in `(u, p)`: states, period and parameter together, so scale `p` to order 1);
    `p_min`, `p_max`, `direction`, `max_points`; integrator `rtol`, `atol`; other
    options of `continuation`.

    **Returns:** `(problem, branch)`: the `PeriodicOrbitProblem` and the `Branch`
    (`branch.states[:, -1]` are the periods; `problem.state(u)` gives `z0`,
    `problem.orbit(u, p)` the full orbit).

    **Raises:** `ValueError` when `orbit` is not a converged, non-trivial orbit.
    """
    name = result_name(orbit.result) if isinstance(orbit, PeriodicOrbit) else None
    if name != "successful":
        why = (f"got {type(orbit).__name__}" if name is None else
               "it is an equilibrium, not an orbit (spurious_root)" if name == "spurious_root"
               else f"its result is {name}: {result_message(orbit.result)}")
        raise ValueError(
            f"`orbit` must be a converged, non-trivial PeriodicOrbit ({why}); start from a "
            "`periodic_orbit` whose result is successful.")
    z0 = np.asarray(orbit.initial_state, float)
    problem = PeriodicOrbitProblem(vector_field, int(section), z0.size,
                                   level=float(z0[section]), rtol=rtol, atol=atol)
    u0 = problem.shooting.unknowns(z0, orbit.period)
    branch = continuation(problem, u0, float(p0), ds=ds, p_min=p_min,
                          p_max=p_max, direction=direction, max_points=max_points, **kwargs)
    return problem, branch
