"""The Hopf normal form: first Lyapunov coefficient, verdict and amplitude law.

At a Hopf point of `z' = F(z, mu)` (`F(0, mu) = 0`, `A = D_z F(0, mu_c)` with a simple
pair `+-i omega_0`), write `F(z) = A z + B(z, z)/2 + C(z, z, z)/6 + ...` with `B = D^2
F(0)`, `C = D^3 F(0)` (here by nested forward-mode autodiff, exact). With `A q = i
omega_0 q`, `A^T p = -i omega_0 p`, `<p, q> = p^H q = 1`, the reduced dynamics on the
centre manifold in the complex coordinate `w` (`z = w q + conj(w q) + ...`) is `w' = (i
omega_0 + sigma'(mu - mu_c)) w + c1 w |w|^2`, with (Kuznetsov, *Elements of Applied
Bifurcation Theory*, 3rd ed., 2004, eqs. 3.20 and 5.39)

    c1 = (1/2) <p, C(q, q, qbar) - 2 B(q, A^-1 B(q, qbar))
                   + B(qbar, (2 i omega_0 - A)^-1 B(q, q))>,

and the first Lyapunov coefficient `l1 = Re(c1) / omega_0`. `l1 < 0`: supercritical
(a stable cycle is born, `|w| = sqrt(-Re(sigma') (mu - mu_c) / Re(c1))`); `l1 > 0`:
subcritical. `sigma' = <p, D_mu A q>` is the speed of the crossing.
"""

import functools
import itertools
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import _program_store
from .._physics.basis import deflection_grid
from .._solution import RESULTS, result_name
from .critical import CriticalPoint


def derivative(f, x0, *vs):
    """`D^k f(x0)[v_1, ..., v_k]` by nested forward mode (complex vectors for a
    holomorphic `f`, such as a polynomial in `jnp`)."""
    if not vs:
        return f(x0)
    return jax.jvp(lambda y: derivative(f, y, *vs[1:]), (x0,), (vs[0],))[1]


def complex_multilinear(real_form, args, conj=None, xp=np):
    """`real_form(*args)`, a real symmetric multilinear form, at complex arguments, by
    expanding each argument into real and imaginary parts (`conj[k]` conjugates
    argument `k`; default none). Concrete arguments (split on the host) and results,
    or traced with `xp=jnp`."""
    split = np.ascontiguousarray if xp is np else jnp.asarray
    parts = [(split(xp.real(a)), split(xp.imag(a))) for a in args]
    conj = conj or (False,) * len(args)
    total = 0.0
    for bits in itertools.product((0, 1), repeat=len(args)):
        bits = bits[::-1]  # argument 0's part alternates fastest
        coeff = np.prod([1.0 + 0.0j] + [-1j if c else 1j for b, c in zip(bits, conj) if b])
        vecs = [part[b] for part, b in zip(parts, bits)]
        total = total + coeff * xp.asarray(real_form(*vecs))
    return total


class HopfNormalForm(eqx.Module):
    """The Hopf normal form at a Hopf point (`first_lyapunov_coefficient`).

    **Fields:** `omega` (the crossing frequency, in the vector field's time unit), `c1`
    (complex), `lyapunov` (`l1 = Re(c1) / omega`), `crossing_speed` (`Re(sigma')`,
    growth rate per unit parameter), `supercritical` (`l1 < 0`), `q`, `p` (eigenvectors,
    `<p, q> = 1`, `q` of unit norm with its largest entry real), `result`.
    """

    omega: float
    c1: complex
    lyapunov: float
    crossing_speed: float
    supercritical: bool
    q: np.ndarray
    p: np.ndarray
    result: RESULTS

    def amplitude(self, delta_mu) -> np.ndarray:
        """`|w|` of the cycle at `mu - mu_c = delta_mu` (NaN on the side without one)."""
        r2 = -self.crossing_speed * np.asarray(delta_mu) / self.c1.real
        return np.sqrt(np.where(r2 >= 0, r2, np.nan))

    def to_dict(self) -> dict:
        return {"omega": self.omega, "c1": [self.c1.real, self.c1.imag],
                "first_lyapunov_coefficient": self.lyapunov,
                "crossing_speed": self.crossing_speed,
                "supercritical": self.supercritical, "result": result_name(self.result)}


def _pair_index(lam, xp=jnp):
    """The index of the eigenvalue of `lam` nearest the imaginary axis with a positive
    imaginary part (`xp`: `np` on the host, `jnp` traced)."""
    return xp.argmin(xp.abs(lam.real) + xp.where(lam.imag > 0, 0.0, xp.inf))


def crossing_index(lam: np.ndarray) -> int:
    """The index in the eigenvalues `lam` of the purely imaginary `i omega`, `omega > 0`.

    **Raises:** `ValueError` when there is none.
    """
    k = int(_pair_index(lam, np))
    if not lam[k].imag > 0 or abs(lam[k].real) > 1e-6 * max(1.0, abs(lam[k])):
        raise ValueError(
            f"no purely imaginary pair at the given parameter (nearest {lam[k]}): pass the "
            "parameter of a converged Hopf point (e.g. from jaxplate.solve_critical_point)."
        )
    return k


def _lyapunov_terms(vector_field: Callable, parameter, size: int):
    """`(eigenvalues of A, omega, q, p, c1, sigma)` of `first_lyapunov_coefficient`,
    traceable: one compiled program where the field is a pytree (`hopf_verdict`)."""
    x0 = jnp.zeros(size)

    def f(z):
        return vector_field(z, parameter)

    a = jax.jacfwd(f)(x0)
    lam, right = jnp.linalg.eig(a)
    k = _pair_index(lam)
    omega = lam[k].imag
    q = right[:, k] / jnp.linalg.norm(right[:, k])
    big = q[jnp.argmax(jnp.abs(q))]
    q = q * jnp.conj(big) / jnp.abs(big)
    lam_l, left = jnp.linalg.eig(a.T)
    p = left[:, jnp.argmin(jnp.abs(lam_l + 1j * omega))]
    p = p / jnp.conj(jnp.vdot(p, q))
    d = functools.partial(derivative, f, x0)  # B and C, by the number of arguments

    def form(args, conj=None):
        return complex_multilinear(d, args, conj, xp=jnp)

    cqqq = form((q, q, q), (False, False, True))
    bqq = form((q, q))
    bqqbar = form((q, q), (False, True))
    h11 = jnp.linalg.solve(a.astype(bqqbar.dtype), bqqbar)
    h20 = jnp.linalg.solve(2j * omega * jnp.eye(size) - a, bqq)
    t1 = form((q, h11))
    t2 = form((q, h20), (True, False))
    c1 = 0.5 * jnp.vdot(p, cqqq - 2 * t1 + t2)
    da = jax.jacfwd(lambda mu: jax.jacfwd(lambda z: vector_field(z, mu))(x0))(
        jnp.asarray(parameter, float))
    sigma = jnp.vdot(p, da @ q)
    return lam, omega, q, p, c1, sigma


def _normal_form(terms) -> HopfNormalForm:
    """The `HopfNormalForm` of `_lyapunov_terms`' arrays (host).

    **Raises:** `ValueError` when the Jacobian has no purely imaginary pair."""
    lam, omega, q, p, c1, sigma = (np.asarray(x) for x in terms)
    crossing_index(lam)  # the check, on the pair `_lyapunov_terms` chose
    c1 = complex(c1)
    result = RESULTS.successful if np.isfinite(c1) else RESULTS.nonfinite
    return HopfNormalForm(
        omega=float(omega), c1=c1, lyapunov=float(c1.real / float(omega)),
        crossing_speed=float(sigma.real), supercritical=bool(c1.real < 0), q=q, p=p,
        result=result,
    )


def first_lyapunov_coefficient(
    vector_field: Callable, parameter: float, size: int
) -> HopfNormalForm:
    """Hopf normal form of `z' = vector_field(z, mu)` at `mu = parameter`.

    **Arguments:** `vector_field(z, mu)` with `vector_field(0, mu) = 0`; the Hopf
    parameter `mu_c`; the state size.

    Convention: `|q| = 1`, `<p, q> = 1`, `z = 2 Re(w q)`; for the planar normal
    form `r' = mu r + a r^3` this gives `l1 = 2 a / omega`.

    **Returns:** a `HopfNormalForm`.

    **Raises:** `ValueError` when the Jacobian has no purely imaginary pair.
    """
    return _normal_form(_lyapunov_terms(vector_field, float(parameter), size))


class HopfVerdict(eqx.Module):
    """Hopf point of a reduced model with its normal form, in SI units.

    **Fields:** `speed` (m/s), `lambda_cr` (the fluid's nondimensional dynamic pressure
    there), `frequency` (rad/s), `normal_form` (nondimensional, parameter `lambda`),
    `supercritical`, `amplitude_constant` `K` (m) of the law `W = K sqrt(lambda -
    lambda_cr)` for the largest plate deflection of the cycle (NaN when subcritical).
    """

    speed: float
    lambda_cr: float
    frequency: float
    normal_form: HopfNormalForm
    supercritical: bool
    amplitude_constant: float

    def max_deflection(self, lam) -> np.ndarray:
        """The normal form's largest deflection (m) at dynamic pressure `lam`."""
        return self.amplitude_constant * np.sqrt(np.asarray(lam) - self.lambda_cr)

    def to_dict(self) -> dict:
        return {"speed": self.speed, "lambda_cr": self.lambda_cr,
                "frequency_hz": self.frequency / (2 * np.pi),
                "supercritical": self.supercritical,
                "amplitude_constant_m": self.amplitude_constant,
                **self.normal_form.to_dict()}


def hopf_parameter(rom, point: CriticalPoint) -> tuple[float, float]:
    """`(V_H, lambda_cr)` of the converged Hopf point `point` of `rom` (the speed
    and the fluid's dynamic pressure parameter there).

    **Raises:** `ValueError` when `point` is not a converged Hopf point.
    """
    if point.kind != "hopf" or not bool(point.converged):
        raise ValueError(f"`point` must be a converged Hopf point, got {point.status}")
    vh = float(point.speed)
    return vh, float(rom.linear.fluid.dynamic_pressure_parameter(rom.linear.plate, vh))


def hopf_verdict(rom, point: CriticalPoint) -> HopfVerdict:
    """Supercritical or subcritical: the Hopf normal form of the reduced model
    `rom` at the Hopf point `point` (from `solve_critical_point(..., "hopf", ...)`),
    with the flow parameter `lambda` (`lambda = lambda_cr (V / V_H)^2`).

    The cycle is `z = 2 Re(w q e^{i omega t})` to leading order, so its largest
    deflection is `2 |w| max_xy |sum_k q_k psi_k|` times the thickness.

    **Raises:** `ValueError` when `point` is not a converged Hopf point, or `rom` has
    no von Karman terms (a linear model's `l1` is 0: no verdict exists).
    """
    if getattr(rom, "nonlinear", None) is None:
        raise ValueError(
            "`rom` has no nonlinear terms, so its first Lyapunov coefficient is 0 and the "
            "Hopf point is degenerate (neither super- nor subcritical): build the reduced "
            "model with von Karman terms, `reduced_model(linear, vonkarman_terms(plate, "
            "modes))` or `build(design, modes, nonlinear=True)`.")
    vh, lam_c = hopf_parameter(rom, point)
    n = rom.size
    nf = _normal_form(_verdict_terms(rom, np.asarray(vh), np.asarray(lam_c)))
    grid = deflection_grid(rom.linear.modes)
    shape = float(np.max(np.abs(grid @ nf.q[:n])))
    k = 2 * shape * float(rom.length) * np.sqrt(-nf.crossing_speed / nf.c1.real) \
        if nf.supercritical else float("nan")
    return HopfVerdict(speed=vh, lambda_cr=lam_c, frequency=nf.omega * float(rom.time_scale),
                       normal_form=nf, supercritical=nf.supercritical,
                       amplitude_constant=float(k))


@_program_store.stored(compiler_options=_program_store.QUICK_COMPILE)
def _verdict_terms(rom, vh, lam_c):
    """`_lyapunov_terms` of `rom`'s field in `lambda` at `lam_c`, one program."""
    def vf(z, lam):
        return rom.vector_field(0.0, z, vh * jnp.sqrt(lam / lam_c))

    return _lyapunov_terms(vf, lam_c, 2 * rom.size)
