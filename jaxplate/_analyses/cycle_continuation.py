"""Branches of periodic orbits by pseudo-arclength continuation, through folds, with
Floquet multipliers and their bifurcations.

The periodic-orbit problem for the continuation engine (`continuation.py`): the
unknowns are `u = (z0 without z0[k], T)` and the residual is the shooting residual
`phi_T(z0; p) - z0` with the phase condition `z0[k] = level` built in (DESIGN.md
section 10), so the Jacobian (forward-mode autodiff through diffrax) is square.
Pseudo-arclength passes folds of the branch, where a stable and an unstable
cycle meet (a subcritical Hopf point's branch turns back there); natural
continuation in the parameter cannot.

Stability on the branch comes from the monodromy matrix on the host: the counts
are the non-trivial multipliers outside the unit circle, real and complex, and a
third entry counts the negative real ones, so that a change is named by the
multiplier that moved (`stability_event`): through `-1` a `period_doubling`, a
complex pair a `torus`, through `+1` a `branch_point` of cycles (at a fold of the
branch the engine reports the `fold` too, at the same parameter).
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .continuation import AbstractContinuationProblem, continuation
from .periodic import PeriodicOrbit, _Flow, _Shooting, periodic_orbit

_UNIT = 1e-7  # |multiplier| beyond 1 + _UNIT counts as outside the unit circle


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

    def _shooting(self):
        flow = _Flow(self.vector_field, float(self.rtol), float(self.atol), 100_000)
        return _Shooting(flow, (self.section,), self.size)

    def state(self, u) -> jnp.ndarray:
        """The initial state `z0` of the unknowns `u`."""
        return self._shooting().state(u, jnp.stack([jnp.asarray(self.level, u.dtype)]))

    def residual(self, u, p, args):
        del args
        return self._shooting()(u, (jnp.stack([jnp.asarray(self.level, u.dtype)]), p))

    def multipliers(self, u, p) -> np.ndarray:
        """Floquet multipliers at `(u, p)`, the trivial one (nearest 1) removed."""
        mult = np.asarray(_monodromy_eigs(self, jnp.asarray(u), jnp.asarray(p)))
        return np.delete(mult, int(np.argmin(np.abs(mult - 1.0))))

    def stability(self, u, p) -> tuple[int, int, int]:
        mult = self.multipliers(u, p)
        out = np.abs(mult) > 1.0 + _UNIT
        real = np.abs(mult.imag) <= 1e-9 * np.maximum(np.abs(mult), 1.0)
        return (int(np.sum(out & real)), int(np.sum(out & ~real)),
                int(np.sum(out & real & (mult.real < 0))))

    def stability_event(self, before, after, onset):
        del onset
        if after[1] != before[1]:
            return "torus"
        if after[2] != before[2]:
            return "period_doubling"
        return "branch_point"

    def orbit(self, u, p, num_saves: int = 129) -> PeriodicOrbit:
        """The `PeriodicOrbit` at a point `(u, p)` of the branch."""
        z0 = np.asarray(self.state(jnp.asarray(u)))
        return periodic_orbit(self.vector_field, z0, float(u[-1]), jnp.asarray(float(p)),
                              section=self.section, level=self.level, rtol=self.rtol,
                              atol=self.atol, num_saves=num_saves)


@eqx.filter_jit
def _monodromy_eigs(problem: PeriodicOrbitProblem, u, p):
    flow = problem._shooting().flow
    z0 = problem.state(u)

    def end(z):
        return flow(z, u[-1], p)[0][-1]

    return jnp.linalg.eigvals(jax.jacfwd(end)(z0))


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
    """
    z0 = np.asarray(orbit.initial_state, float)
    size = z0.size
    problem = PeriodicOrbitProblem(vector_field, int(section), size,
                                   level=float(z0[section]), rtol=rtol, atol=atol)
    free = np.asarray([i for i in range(size) if i != section], int)
    u0 = np.concatenate([z0[free], [float(orbit.period)]])
    branch = continuation(problem, jnp.asarray(u0), float(p0), ds=ds, p_min=p_min,
                          p_max=p_max, direction=direction, max_points=max_points, **kwargs)
    return problem, branch
