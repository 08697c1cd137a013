"""The seed's nonlinear mode: a Shaw-Pierre invariant manifold, graph style.

For the reduced model in first-order form `z' = F(z)` (`z = (q, p)`, 2n states,
`jaxplate._models.system`), the master coordinates are one mode's displacement and
velocity, `(u, v) = (q_k, p_k)`, and every other state is a function of them on the
manifold (seed section 3, eqs. 17-25; Shaw & Pierre, J. Sound Vib. 164, 1993):

    z_s = W(u, v) = L (u, v) + sum_{i+j=3} c_ij u^i v^j + O(5).

- Linear part (seed eq. 25): the plane of the critical eigenpair `phi` of
  `Gamma(V)`, `E = [Re phi, Im phi]`, written over its master rows:
  `L = E_s E_m^-1`. The master mode `k` is the one with the largest displacement
  component in `phi` (eq. 25 divides by it).
- Cubic part: the invariance equations `F_s(z(u, v)) = DW(u, v) F_m(z(u, v))`
  matched at cubic order. The cubic part of their residual is affine in the cubic
  coefficients `c`; it is taken exactly by autodiff (the third derivative along a
  ray `(u, v) = eps (cos t, sin t)` at `eps = 0`) at four directions `t`, which
  determine a homogeneous cubic in two variables, and the linear system is solved.
  The von Karman force is odd, so there are no even terms and the first
  neglected order is five: the invariance residual falls like `amplitude^5`.
- Reduced dynamics: `(u, v)' = F_m(z(u, v))`, a two-dimensional system whose
  limit cycle (by shooting, `periodic_orbit`) gives the amplitude of the
  self-sustained vibration at the speed.

A power series is valid for moderate amplitudes only (the seed's own caveat):
compare with `limit_cycle` (exact, shooting on the full model).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._physics.basis import max_deflection
from .._solution import RESULTS, result_name
from .periodic import PeriodicOrbit, periodic_orbit

_DIRECTIONS = np.array([0.0, 0.25, 0.5, 0.75]) * np.pi


def _monomials(u, v):
    return jnp.stack([u**3, u**2 * v, u * v**2, v**3])


class NonlinearMode(eqx.Module):
    """A nonlinear mode of the reduced model at one speed (`nonlinear_mode`).

    **Fields:** `speed` (m/s), `master` (mode index `k`), `linear` (`L`, shape
    `(2n - 2, 2)`), `cubic` (`(2n - 2, 4)`, coefficients of `u^3, u^2 v, u v^2,
    v^3`), `eigenvalue` (the critical eigenvalue, nondimensional), `rom`.
    """

    speed: float
    master: int = eqx.field(static=True)
    linear: Float[Array, "s 2"]
    cubic: Float[Array, "s 4"]
    eigenvalue: complex
    rom: object

    def state(self, u, v, cubic=None) -> Float[Array, " 2n"]:
        """The full nondimensional state on the manifold at master `(u, v)`."""
        c = self.cubic if cubic is None else cubic
        slaves = self.linear @ jnp.stack([u, v]) + c @ _monomials(u, v)
        return _assemble(self.rom.size, self.master, u, v, slaves)

    def invariance_residual(self, u, v, cubic=None) -> Float[Array, " s"]:
        """`F_s(z) - DW F_m(z)` at master `(u, v)`: zero on an invariant manifold."""
        n, k = self.rom.size, self.master
        c = self.cubic if cubic is None else cubic

        def slaves(w):
            return self.linear @ w + c @ _monomials(w[0], w[1])

        w = jnp.stack([u, v])
        z = self.state(u, v, c)
        f = self.rom.vector_field(0.0, z, self.speed)
        fm, fs = f[np.array([k, n + k])], _slave_part(f, n, k)
        return fs - jax.jacfwd(slaves)(w) @ fm

    def reduced_vector_field(self, t, w, args=None) -> Float[Array, " 2"]:
        """`(u, v)' = F_m(z(u, v))`: the dynamics on the mode (diffrax signature)."""
        del t, args
        n, k = self.rom.size, self.master
        f = self.rom.vector_field(0.0, self.state(w[0], w[1]), self.speed)
        return f[np.array([k, n + k])]


class ModeCycle(eqx.Module):
    """The limit cycle of a nonlinear mode's reduced dynamics, in SI units.

    **Fields:** `period` (s), `max_deflection` (m, over the plate and the cycle,
    the slaves included), `orbit` (the 2-D `PeriodicOrbit`), `result`.
    """

    period: float
    max_deflection: float
    orbit: PeriodicOrbit
    result: RESULTS

    def to_dict(self) -> dict:
        return {"period_s": self.period, "max_deflection_m": self.max_deflection,
                "result": result_name(self.result)}


def _assemble(n, k, u, v, slaves):
    idx = np.array([i for i in range(2 * n) if i not in (k, n + k)])
    z = jnp.zeros(2 * n, slaves.dtype).at[idx].set(slaves)
    return z.at[k].set(u).at[n + k].set(v)


def _slave_part(x, n, k):
    idx = np.array([i for i in range(2 * n) if i not in (k, n + k)])
    return x[..., idx]


def nonlinear_mode(rom, speed, order: int = 3, master: int | None = None) -> NonlinearMode:
    """The seed's nonlinear mode of `rom` at `speed` (m/s), to cubic order.

    **Arguments:** `rom` (a `ReducedModel` with von Karman terms of a plate: odd
    force), `speed`, `order` (3; higher orders are not implemented yet), `master`
    (flat index of the master mode; default the largest displacement component of
    the critical eigenvector, as eq. 25 requires a non-zero one).

    The critical eigenpair is the complex pair with the largest real part (the
    one that crosses at the Hopf point).

    **Raises:** `ValueError` for an order other than 3, a shell (quadratic
    terms), or no complex pair.
    """
    if order != 3:
        raise ValueError(f"`order` must be 3 (orders 5, 7, ... are not implemented), got "
                         f"{order!r}.")
    if rom.nonlinear is not None and rom.nonlinear.shell:
        raise ValueError("nonlinear_mode needs an odd force (a flat plate): shells bring "
                         "quadratic terms, not implemented here.")
    n = rom.size
    lam, vec = (np.asarray(x) for x in rom.eigenpairs(speed))
    lam = lam / float(rom.time_scale)
    upper = np.flatnonzero(lam.imag > 1e-9)
    if upper.size == 0:
        raise ValueError("the linearisation has no oscillatory pair at this speed.")
    j = upper[np.argmax(lam[upper].real)]
    phi = vec[:, j]
    k = int(np.argmax(np.abs(phi[:n]))) if master is None else int(master)
    if not 0 <= k < n or abs(phi[k]) < 1e-8 * np.abs(phi[:n]).max():
        raise ValueError(f"`master` must be a mode index in [0, {n}) with a non-zero "
                         f"component in the critical eigenvector, got {master!r}.")
    e = np.stack([phi.real, phi.imag], axis=1)
    em = e[[k, n + k]]
    linear = _slave_part(e.T, n, k).T @ np.linalg.inv(em)
    mode = NonlinearMode(float(speed), k, jnp.asarray(linear),
                         jnp.zeros((2 * n - 2, 4)), complex(lam[j]), rom)
    cubic = _solve_cubic(mode)
    return eqx.tree_at(lambda m: m.cubic, mode, cubic)


@eqx.filter_jit
def _cubic_residuals(mode: NonlinearMode, c):
    """Cubic parts of the invariance residual at the four directions, stacked."""

    def along(t):
        cu, su = jnp.cos(t), jnp.sin(t)

        def res(eps):
            return mode.invariance_residual(eps * cu, eps * su, c)

        # d^3/d eps^3 at 0, divided by 3!: the cubic part (the residual is odd).
        def d1(e):
            return jax.jvp(res, (e,), (1.0,))[1]

        def d2(e):
            return jax.jvp(d1, (e,), (1.0,))[1]

        return jax.jvp(d2, (0.0,), (1.0,))[1] / 6.0

    return jnp.concatenate([along(t) for t in _DIRECTIONS])


def _solve_cubic(mode: NonlinearMode):
    shape = mode.cubic.shape
    c0 = jnp.zeros(shape)

    def flat(cv):
        return _cubic_residuals(mode, cv.reshape(shape))

    r0 = flat(c0.ravel())
    jac = jax.jacfwd(flat)(c0.ravel())
    sol = np.linalg.solve(np.asarray(jac), -np.asarray(r0))
    return jnp.asarray(sol.reshape(shape))


def mode_limit_cycle(mode: NonlinearMode, amplitude_guess: float, period_guess=None,
                     **kwargs) -> ModeCycle:
    """The limit cycle of the mode's reduced dynamics, from a guess of the master
    amplitude (nondimensional, in thicknesses) at the turning point `v = 0`.

    Not validated yet (internal): on the piston panel, modes built past the Hopf
    point give cycles 9 % (at 1.001 V_H) and 40 % (at 1.01 V_H) larger than the
    exact ones, although the mode built at V_H reproduces the exact amplitude law.
    Measured cause: at V_H the partner of the coalescing pair has the same
    frequency as the critical pair (eigenvalues -0.159 +- 1.90394i and
    0 +- 1.90394i: piston damping is proportional to the mass), so the cubic
    coefficients carry the divisor `lambda_p - (2 lambda + conj(lambda)) =
    -0.159 - 2 sigma`, which moves by 14 % between V_H and 1.001 V_H as the
    growth rate `sigma` enters it; the cycle, whose growth is balanced, does not
    see that. A mode computed with the speed as an unfolding parameter at V_H (or
    the parametrisation method) is the fix to try.
    """
    rom = mode.rom
    period = 2 * np.pi / abs(mode.eigenvalue.imag) if period_guess is None else period_guess
    orbit = periodic_orbit(mode.reduced_vector_field, [amplitude_guess, 0.0], period,
                           section=1, **kwargs)
    states = jax.vmap(lambda w: mode.state(w[0], w[1]))(orbit.states)
    theta = np.asarray(states)[:, : rom.size] * float(rom.length)
    return ModeCycle(period=float(orbit.period) / float(rom.time_scale),
                     max_deflection=float(max_deflection(theta, rom.linear.modes).max()),
                     orbit=orbit, result=orbit.result)
