"""The nonlinear mode of a Hopf point by the parametrisation method, unfolded in the
flow parameter, to any odd order.

At a Hopf point `mu_c` of `z' = F(z, mu) = Gamma(mu) z + N(z)` (the reduced model:
the fluid is linear and speed-dependent, the von Karman force `N` is not), with
`Gamma(mu_c) q = i omega q`, `p^H Gamma(mu_c) = i omega p^H`, `p^H q = 1`, the
three-dimensional centre manifold of the system with `mu' = 0` is parametrised as

    z = W(w, wbar, mu) = sum W_abc w^a wbar^b (mu - mu_c)^c,   W_100 = q,

with the reduced dynamics on it in normal form (Haller & Ponsioen's parametrisation
style, as in SSMTool and MORFE; Kuznetsov, *Elements of Applied Bifurcation Theory*,
sec. 8.7 for the unfolded Hopf normal form)

    w' = w g(|w|^2, mu),   g = i omega + sum R_(b+1, b, c) |w|^(2b) (mu - mu_c)^c.

The invariance equation `DW (w', wbar', 0) = F(W, mu)` is matched monomial by
monomial in order of the weighted degree `a + b + 2c` (`mu - mu_c` counts twice,
as `|w|^2 ~ mu - mu_c` on the cycle). At each monomial it is the linear system

    (i (a - b) omega - Gamma_0) W_abc + q R_abc + qbar conj(R_bac) = E_abc,

with `E_abc` collected from the lower orders: the Taylor coefficients of `Gamma`
in `mu` (exact, nested forward mode) times `W`, the multilinear forms of `N`
(quadratic and cubic; exact, nested forward mode) at the lower `W`, and the
products of the lower `W` and `R`. Where `a - b = 1` the operator is singular in
the direction `q` and `R_abc = p^H E_abc` is kept in the normal form (`W_abc` is
the solution with `p^H W_abc = 0`); `a - b = -1` is its complex conjugate; every
other monomial is non-resonant. `R_101` is the crossing speed `sigma'` and `R_210`
the first Lyapunov coefficient's `c1` (`first_lyapunov_coefficient`).

The cycle of amplitude `rho = |w|` at `mu` solves `Re g(rho^2, mu) = 0`, its
frequency is `Im g`, and its shape is `W(rho e^(i t), rho e^(-i t), mu)`. Because
the manifold is built at the Hopf point and unfolded in `mu`, every divisor
`i k omega - lambda_j` is that of the neutral pair: the graph-style mode built at
each speed (`nonlinear_mode`) divides by the growth rate of the unstable pair
instead, which is what makes it drift past the onset.
"""

import itertools
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._physics.basis import deflection_grid
from .critical import CriticalPoint
from .normal_form import complex_multilinear, critical_pair, hopf_parameter


def _exponents(order: int) -> list[tuple[int, int, int]]:
    """`(a, b, c)` with `2 <= a + b + 2 c <= order`, `a + b >= 1`, by weighted degree."""
    out = []
    for d in range(2, order + 1):
        for c in range(0, d // 2 + 1):
            for a in range(d - 2 * c, -1, -1):
                b = d - 2 * c - a
                if a + b >= 1:
                    out.append((a, b, c))
    return out


def _weighted_degree(k) -> int:
    return k[0] + k[1] + 2 * k[2]


def _derivative_at_zero(f, vs):
    """`D^k f(0)[v_1, ..., v_k]` for real vectors (nested forward mode)."""

    def d(x, *rest):
        if not rest:
            return f(x)
        return jax.jvp(lambda y: d(y, *rest[1:]), (x,), (rest[0],))[1]

    return d(jnp.zeros(vs[0].shape[-1], vs[0].dtype), *vs)


@eqx.filter_jit
def _taylor(jacobian, mu, count: int):
    """`[J(mu), J'(mu), J''(mu)/2, ...]`, `count + 1` Taylor coefficients (forward mode)."""
    out, g = [jacobian(mu)], jacobian
    for j in range(1, count + 1):
        g = jax.jacfwd(g)
        out.append(g(mu) / float(np.prod(range(1, j + 1))))
    return out


@eqx.filter_jit
def _batched_form(f, *vs):
    return jax.vmap(lambda *v: _derivative_at_zero(f, v))(*vs)


def _real_form(f):
    """`D^degree f(0)[v_1, ..., v_degree]` for real vectors, vectorised over a batch.

    One compiled program per degree and batch size: batches are padded with zero
    vectors (which add nothing to a multilinear form) to the next power of two
    (at least 128),
    and `f` may be a pytree (an `eqx.Module`), so a new model of the same
    structure reuses the programs.
    """

    def form(*vs):
        size = vs[0].shape[0]
        pad = max(128, 1 << max(size - 1, 0).bit_length())
        padded = [np.concatenate([v, np.zeros((pad - size,) + v.shape[1:], v.dtype)])
                  for v in vs]
        return np.asarray(_batched_form(f, *padded))[:size]

    return form


def _complex_batch(form, args) -> np.ndarray:
    """A real symmetric multilinear `form` at complex batched arguments (each
    argument expanded into its real and imaginary parts)."""
    return complex_multilinear(lambda _, *vecs: form(*vecs), None, args,
                                (False,) * len(args))


def _compositions(kappa, parts: int, known: dict):
    """Ordered tuples of `parts` known exponents (non-zero `W`) summing to `kappa`."""
    keys = [k for k in known if all(k[i] <= kappa[i] for i in range(3))]
    for combo in itertools.product(keys, repeat=parts - 1):
        rest = tuple(kappa[i] - sum(c[i] for c in combo) for i in range(3))
        if rest in known:
            yield combo + (rest,)


def parametrise_hopf(
    jacobian: Callable, nonlinear: Callable, mu_c: float, size: int, order: int,
    *, degree: int = 3,
) -> dict:
    """The parametrisation of the unfolded Hopf point of `z' = jacobian(mu) z +
    nonlinear(z)` at `mu_c` to weighted order `order` (odd, >= 3).

    **Arguments:** `jacobian(mu)` -> `(size, size)`; `nonlinear(z)`, a polynomial of
    degree <= `degree` (2 or 3) with no linear part; `mu_c`; `size`; `order`.

    **Returns:** a dict with `omega`, `q`, `p`, `W` (`{(a, b, c): vector}`), `R`
    (`{(a, b, c): complex}` for the resonant `a = b + 1`).
    """
    if not (isinstance(order, int) and order >= 3 and order % 2 == 1):
        raise ValueError(f"`order` must be an odd integer >= 3, got {order!r}.")
    taylor = [np.asarray(t) for t in _taylor(jacobian, jnp.asarray(float(mu_c)), order // 2)]
    a0 = taylor[0]
    omega, q, p = critical_pair(a0)
    forms = {d: _real_form(nonlinear) for d in range(2, degree + 1)}
    probe = np.random.default_rng(0).standard_normal((1, size))
    active = {d: f for d, f in forms.items()
              if np.any(np.asarray(f(*([jnp.asarray(probe)] * d))) != 0)}
    w = {(1, 0, 0): q, (0, 1, 0): np.conj(q)}
    r = {(1, 0, 0): 1j * omega}
    eye = np.eye(size)
    bordered = np.block([[1j * omega * eye - a0, q[:, None]],
                         [np.conj(p)[None, :], np.zeros((1, 1))]])
    for kappa in _exponents(order):
        a, b, c = kappa
        if a < b:  # the conjugate of (b, a, c), set with it
            continue
        e = np.zeros(size, complex)
        for j in range(1, c + 1):  # Gamma_j (mu - mu_c)^j W_(a, b, c - j)
            if (a, b, c - j) in w:
                e = e + taylor[j] @ w[(a, b, c - j)]
        for d in active:  # N's d-linear form at the lower W
            combos = list(_compositions(kappa, d, w))
            if combos:
                args = [np.stack([w[cmb[i]] for cmb in combos]) for i in range(d)]
                e = e + _complex_batch(active[d], args).sum(axis=0) / np.prod(range(1, d + 1))
        # minus DW (w', wbar'): the lower W times the lower R (and conj(R) for wbar').
        for alpha, wa in w.items():
            for rho, rv in r.items():
                if alpha[0] >= 1:
                    tgt = (alpha[0] - 1 + rho[0], alpha[1] + rho[1], alpha[2] + rho[2])
                    if tgt == kappa:
                        e = e - alpha[0] * wa * rv
                if alpha[1] >= 1:  # wbar' = conj(R_(b, a, c)) wbar^(a) w^(b) ...
                    tgt = (alpha[0] + rho[1], alpha[1] - 1 + rho[0], alpha[2] + rho[2])
                    if tgt == kappa:
                        e = e - alpha[1] * wa * np.conj(rv)
        if not np.any(e):
            continue  # exactly zero (parity): no term
        if a - b == 1:
            sol = np.linalg.solve(bordered, np.concatenate([e, [0.0]]))
            w[kappa], r[kappa] = sol[:-1], complex(sol[-1])
        else:
            w[kappa] = np.linalg.solve(1j * (a - b) * omega * eye - a0, e)
        if a != b:
            w[(b, a, c)] = np.conj(w[kappa])
    return {"omega": omega, "q": q, "p": p, "W": w, "R": r}


class HopfManifold(eqx.Module):
    """The nonlinear mode of a Hopf point of a reduced model, unfolded in `lambda`
    (`hopf_manifold`).

    **Fields:** `order` (weighted order solved), `speed` (m/s, the Hopf speed),
    `lambda_cr`, `omega` (nondimensional crossing frequency), `exponents` (`(K, 3)`,
    `(a, b, c)` of `w^a wbar^b (lambda - lambda_cr)^c`), `coefficients` (`(K, 2n)`
    complex `W`), `normal_form` (`{(b + 1, b, c): R}`), `rom`.
    """

    order: int = eqx.field(static=True)
    speed: float
    lambda_cr: float
    omega: float
    exponents: np.ndarray
    coefficients: np.ndarray
    normal_form: dict
    rom: object

    def terms(self, order=None) -> tuple[int, np.ndarray]:
        """`(order, keep)`: `order` checked (default: the order solved) and the mask of
        the monomials (`exponents`, `coefficients`) of weighted order up to it."""
        order = self.order if order is None else int(order)
        if order > self.order or order < 3 or order % 2 == 0:
            raise ValueError(f"`order` must be odd, in [3, {self.order}], got {order}.")
        keep = self.exponents[:, 0] + self.exponents[:, 1] + 2 * self.exponents[:, 2] <= order
        return order, keep

    def growth(self, rho2, lam, order=None):
        """`g(|w|^2, lambda) - i omega`: `Re` is the growth rate of the amplitude,
        `Im` the frequency shift (nondimensional)."""
        order, _ = self.terms(order)
        mu = np.asarray(lam, float) - self.lambda_cr
        out = 0.0
        for (a, b, c), rv in self.normal_form.items():
            if (a, b, c) != (1, 0, 0) and a + b + 2 * c <= order:
                out = out + rv * np.asarray(rho2) ** b * mu**c
        return out

    def amplitude(self, lam, order=None) -> np.ndarray:
        """`|w|` of the cycle at each `lambda` (NaN where the truncated normal form has
        no positive root): the smallest positive root of `Re g(rho^2, lambda) = 0`."""
        order, _ = self.terms(order)
        lams = np.atleast_1d(np.asarray(lam, float))
        out = np.full(lams.shape, np.nan)
        top = (order - 1) // 2
        for i, lm in enumerate(lams):
            mu = lm - self.lambda_cr
            coeffs = np.zeros(top + 1)
            for (a, b, c), rv in self.normal_form.items():
                if (a, b, c) != (1, 0, 0) and a + b + 2 * c <= order:
                    coeffs[b] += rv.real * mu**c
            roots = np.roots(coeffs[::-1]) if np.any(coeffs[1:]) else np.array([])
            good = [x.real for x in roots if abs(x.imag) <= 1e-10 * abs(x) and x.real > 0]
            if good:
                out[i] = np.sqrt(min(good))
        return out if np.ndim(lam) else out[0]

    def frequency(self, lam, order=None) -> np.ndarray:
        """Frequency (rad/s) of the cycle at each `lambda`."""
        rho = self.amplitude(lam, order)
        shift = np.imag(self.growth(rho**2, lam, order))
        return (self.omega + shift) * float(self.rom.time_scale)

    def states(self, lam, order=None, num: int = 64) -> np.ndarray:
        """Nondimensional states `(num, 2n)` over one cycle at `lambda` (a scalar),
        starting where `Re w` is largest (NaN when there is no cycle)."""
        order, keep = self.terms(order)
        rho = float(self.amplitude(float(lam), order))
        t = np.linspace(0.0, 2 * np.pi, num, endpoint=False)
        wv = rho * np.exp(1j * t)
        mu = float(lam) - self.lambda_cr
        ex = self.exponents[keep]
        mono = wv[:, None] ** ex[:, 0] * np.conj(wv)[:, None] ** ex[:, 1] * mu ** ex[:, 2]
        return np.real(mono @ self.coefficients[keep])

    def max_deflection(self, lam, order=None) -> np.ndarray:
        """Largest `|w|` (m) over the plate and the cycle at each `lambda`."""
        grid = deflection_grid(self.rom.linear.modes)
        n, h = self.rom.size, float(self.rom.length)
        lams = np.atleast_1d(np.asarray(lam, float))
        out = np.array([np.max(np.abs(self.states(lm, order)[:, :n] @ grid.T)) * h
                        if np.isfinite(self.amplitude(lm, order)) else np.nan for lm in lams])
        return out if np.ndim(lam) else out[0]

    def cycle_guess(self, lam, order=None) -> tuple[np.ndarray, float]:
        """`(states, period)` in the system's nondimensional units: samples over the
        predicted cycle, a start for `limit_cycle(..., guess=...)`."""
        z = self.states(lam, order)
        rho = float(self.amplitude(float(lam), order))
        freq = self.omega + float(np.imag(self.growth(rho**2, float(lam), order)))
        if not np.isfinite(rho):
            raise ValueError(f"the truncated normal form (order {order or self.order}) has "
                             "no cycle at "
                             f"lambda = {float(lam):.6g} (lambda_cr = {self.lambda_cr:.6g}).")
        return z, 2 * np.pi / freq

    def invariance_residual(self, w: complex, lam: float, order=None) -> np.ndarray:
        """`F(W, lambda) - DW (w', wbar')` at the master coordinate `w` (complex) and
        `lambda`: zero on an invariant manifold; falls like the first neglected
        weighted order as `(w, lambda - lambda_cr)` shrink like `(eps, eps^2)`."""
        order, keep = self.terms(order)
        ex, cf = self.exponents[keep], self.coefficients[keep]
        mu = float(lam) - self.lambda_cr
        wb = np.conj(w)

        def mono(da, db):
            a, b = ex[:, 0] - da, ex[:, 1] - db
            with np.errstate(divide="ignore", invalid="ignore"):
                m = np.where((a >= 0) & (b >= 0),
                             w ** np.maximum(a, 0) * wb ** np.maximum(b, 0), 0.0)
            return m * mu ** ex[:, 2]

        z = np.real(mono(0, 0) @ cf)
        dw = (ex[:, 0] * mono(1, 0)) @ cf
        dwb = (ex[:, 1] * mono(0, 1)) @ cf
        wdot = w * (1j * self.omega + self.growth(abs(w) ** 2, lam, order))
        speed = self.speed * np.sqrt(float(lam) / self.lambda_cr)
        f = np.asarray(self.rom.vector_field(0.0, jnp.asarray(z), speed))
        return f - np.real(dw * wdot + dwb * np.conj(wdot))

    def to_dict(self) -> dict:
        return {"order": self.order, "speed": self.speed, "lambda_cr": self.lambda_cr,
                "omega": self.omega,
                "normal_form": {f"{a}{b}{c}": [v.real, v.imag]
                                for (a, b, c), v in self.normal_form.items()}}


class _JacobianInLambda(eqx.Module):
    """`Gamma(V(lambda))`, `V = V_H sqrt(lambda / lambda_cr)`."""

    rom: object
    speed: float
    lambda_cr: float

    def __call__(self, lam):
        return self.rom.first_order_matrix(self.speed * jnp.sqrt(lam / self.lambda_cr))


class _FirstOrderForce(eqx.Module):
    """The reduced model's nonlinear part in first-order form, `(0, -Mh^-1 Nh(q))`."""

    rom: object

    def __call__(self, z):
        n = self.rom.size
        return jnp.concatenate([jnp.zeros(n, z.dtype),
                                -self.rom.mass_inv @ self.rom.nonlinear_force(z[:n])])


def hopf_manifold(rom, point: CriticalPoint, order: int = 7) -> HopfManifold:
    """The nonlinear mode of the reduced model `rom` at the Hopf point `point`, by
    the parametrisation method to weighted order `order` (odd), unfolded in the
    flow parameter `lambda` (`lambda = lambda_cr (V / V_H)^2`).

    **Returns:** a `HopfManifold`: its `amplitude`, `frequency` and
    `max_deflection` at any `lambda` are the predictions of the truncated normal
    form (order 3 is `hopf_verdict`'s law `K sqrt(lambda - lambda_cr)`).

    **Raises:** `ValueError` for a point that is not a converged Hopf point, or a
    bad `order`.
    """
    vh, lam_c = hopf_parameter(rom, point)
    n = rom.size

    jacobian = _JacobianInLambda(rom, vh, lam_c)
    par = parametrise_hopf(jacobian, _FirstOrderForce(rom), lam_c, 2 * n, order, degree=3)
    keys = sorted(par["W"], key=lambda k: (_weighted_degree(k), k))
    return HopfManifold(
        order=order, speed=vh, lambda_cr=lam_c, omega=par["omega"],
        exponents=np.asarray(keys, int), coefficients=np.stack([par["W"][k] for k in keys]),
        normal_form=dict(par["R"]), rom=rom,
    )

