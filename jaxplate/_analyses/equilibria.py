"""Static equilibria (buckled states) of the reduced model past divergence.

At a divergence speed `V_d` the flat state loses stability through a pitchfork
(flat plate: `R(-theta) = -R(theta)`, so buckled states come in pairs `+-theta`).
Near onset, with `x` the divergence mode and `theta = s x`,
`x.K(V).x s + x.R(x) s^3 = 0` gives `s^2 = -x.K(V).x / x.R(x) ~ (V - V_d)`: the
amplitude grows like `sqrt(V - V_d)`. Each state is solved by Newton
(optimistix) on `Kh(V) q + Nh(q) = 0` with the autodiff Jacobian, continued in
speed from the previous state; its stability comes from the eigenvalues of the
linearisation `Mh x'' + Ch x' + (Kh(V) + dNh/dq) x = 0`.
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._models.reduced import ReducedModel
from .._validation import check_count
from .stability import unstable_counts as _counts


@eqx.filter_jit
def _newton(model: ReducedModel, q0, speed, rtol, atol, max_steps):
    solver = optx.Newton(rtol=rtol, atol=atol)
    sol = optx.root_find(
        lambda q, v: model.static_residual(q, v),
        solver,
        q0,
        args=speed,
        max_steps=max_steps,
        throw=False,
    )
    return sol.value, sol.result, sol.stats["num_steps"]


@eqx.filter_jit
def _linearised_eigenvalues(model: ReducedModel, q, speed):
    jac = model.jacobian(jnp.concatenate([q, jnp.zeros_like(q)]), speed)
    return jnp.linalg.eigvals(jax.lax.stop_gradient(jac))


def _deflection_grid(modes: int, points: int = 41):
    """`psi_(i,j)` on a `points x points` grid of the unit square, `(points^2, N)`."""
    t = np.linspace(0.0, 1.0, points)
    s = np.sin(np.pi * np.outer(t, np.arange(1, modes + 1)))
    return np.einsum("xi,yj->xyij", s, s).reshape(points * points, modes * modes)


@dataclasses.dataclass(frozen=True)
class EquilibriumBranch:
    """A branch of static states against speed (SI units).

    **Fields:** `speeds` (m/s), `theta` (m, `(S, N)`), `max_deflection` (m, the
    largest `|w|` on a 41 x 41 grid of the plate), `real_unstable`,
    `complex_unstable` (counts of the linearisation, as in `stability_map`),
    `newton_steps`, `converged` (bool per speed), `divergence_speed` (m/s, the
    pitchfork), `sign` (+1 or -1, which of the pair).
    """

    speeds: np.ndarray
    theta: np.ndarray
    max_deflection: np.ndarray
    real_unstable: np.ndarray
    complex_unstable: np.ndarray
    newton_steps: np.ndarray
    converged: np.ndarray
    divergence_speed: float
    sign: int

    @property
    def stable(self) -> np.ndarray:
        return (self.real_unstable == 0) & (self.complex_unstable == 0)

    def to_dict(self) -> dict:
        return {
            "divergence_speed": self.divergence_speed,
            "sign": self.sign,
            "speeds": self.speeds.tolist(),
            "max_deflection": self.max_deflection.tolist(),
            "stable": self.stable.tolist(),
            "real_unstable": self.real_unstable.tolist(),
            "complex_unstable": self.complex_unstable.tolist(),
            "newton_steps": self.newton_steps.tolist(),
            "converged": self.converged.tolist(),
            "theta": self.theta.tolist(),
        }


def equilibrium_branch(
    model: ReducedModel,
    speeds=None,
    *,
    mode: int = 0,
    sign: int = 1,
    rtol: float = 1e-11,
    atol: float = 1e-12,
    max_steps: int = 50,
) -> EquilibriumBranch:
    """Buckled states born at divergence speed number `mode`, continued in speed.

    **Arguments:**

    - `model`: a `ReducedModel` with von Karman terms.
    - `speeds`: ascending speeds above the divergence speed (m/s); default 40
      speeds from `1.0001 V_d` to `1.5 V_d`.
    - `mode`: which divergence speed (0 = the first).
    - `sign`: `+1` or `-1`, the member of the symmetric pair to follow.
    - `rtol`, `atol`, `max_steps`: Newton settings (nondimensional state).

    **Returns:** an `EquilibriumBranch`; speeds where Newton failed have
    `converged = False` (try a finer speed grid).

    **Raises:** `ValueError` if the model has no nonlinear terms, `mode` is out of
    range, or `speeds` is not ascending above the divergence speed.
    """
    if model.nonlinear is None:
        raise ValueError(
            "`model` has no von Karman terms: build it with reduced_model(linear, "
            "vonkarman_terms(...)) to find buckled states."
        )
    if sign not in (1, -1):
        raise ValueError(f"`sign` must be +1 or -1, got {sign!r}.")
    vdiv, shapes = (np.asarray(x) for x in model.linear.divergence_modes())
    finite = np.isfinite(vdiv)
    if not 0 <= mode < finite.sum():
        raise ValueError(
            f"`mode` must be in [0, {finite.sum()}) (the model has {finite.sum()} "
            f"divergence speeds), got {mode}."
        )
    vd = float(vdiv[mode])
    if speeds is None:
        speeds = vd * np.linspace(1.0001, 1.5, 40)
    speeds = np.asarray(speeds, dtype=float)
    if speeds.ndim != 1 or speeds.size == 0 or np.any(np.diff(speeds) <= 0):
        raise ValueError("`speeds` must be a non-empty ascending 1-D array (m/s).")
    if speeds[0] <= vd:
        raise ValueError(
            f"`speeds` must start above the divergence speed {vd:.6g} m/s, got {speeds[0]}."
        )
    check_count("max_steps", max_steps, "Newton steps")

    # Predictor from the pitchfork's normal form (module docstring), nondimensional.
    x = jnp.asarray(shapes[:, mode])
    x = x / jnp.max(jnp.abs(x))
    kxx = float(x @ (model.stiffness(speeds[0]) @ x))
    rx = float(x @ model.nonlinear_force(x))
    q = sign * np.sqrt(max(-kxx / rx, 1e-12)) * x

    grid = _deflection_grid(model.linear.modes)
    omega = 1.0  # eigenvalues of the nondimensional linearisation
    out = {k: [] for k in ("theta", "wmax", "nr", "nc", "steps", "ok")}
    v_prev = speeds[0]
    for v in speeds:
        # Predictor: the normal form's amplitude ~ sqrt(V^2 - V_d^2).
        q = q * np.sqrt((v**2 - vd**2) / (v_prev**2 - vd**2))
        q_new, result, steps = _newton(model, q, jnp.asarray(v), rtol, atol, max_steps)
        q_new = np.asarray(q_new)
        # A Newton step that falls back onto the flat state is a failure here.
        ok = (
            bool(result == optx.RESULTS.successful)
            and bool(np.all(np.isfinite(q_new)))
            and np.linalg.norm(q_new) > 0.1 * np.linalg.norm(q)
        )
        if ok:
            q, v_prev = q_new, v
        eigs = np.asarray(_linearised_eigenvalues(model, q_new, jnp.asarray(v)))
        nr, nc = _counts(eigs, omega)
        theta = np.asarray(q_new) * float(model.length)
        out["theta"].append(theta)
        out["wmax"].append(float(np.max(np.abs(grid @ theta))))
        out["nr"].append(nr)
        out["nc"].append(nc)
        out["steps"].append(int(steps))
        out["ok"].append(ok)
    return EquilibriumBranch(
        speeds=speeds,
        theta=np.array(out["theta"]),
        max_deflection=np.array(out["wmax"]),
        real_unstable=np.array(out["nr"]),
        complex_unstable=np.array(out["nc"]),
        newton_steps=np.array(out["steps"]),
        converged=np.array(out["ok"]),
        divergence_speed=vd,
        sign=sign,
    )
