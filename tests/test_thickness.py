"""The variable-thickness plate `h = h0 (1 + sum c_kl P_k P_l)`: its Galerkin mass and
stiffness against the uniform plate, an independent quadrature, symmetry, the
Rayleigh-Ritz bound, mass conservation, finite-difference gradients, bad input."""

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
import pytest
from scipy import integrate

import jaxplate as jp
from jaxplate._physics.thickness import quadrature_points

A, B, H0, E, NU, RHO = 0.7, 0.4, 0.01, 7.0e10, 0.33, 2700.0
PLATE = jp.Plate(a=A, b=B, h=H0, E=E, nu=NU, rho=RHO)
# A general thickness: degree 2 in x, 2 in y, every coefficient non-zero.
COEFFS = np.array([[0.05, 0.1, -0.04], [0.2, -0.06, 0.03], [0.08, 0.02, -0.05]])


def vplate(coefficients, plate=PLATE):
    return jp.VariableThicknessPlate(plate=plate, coefficients=coefficients)


def relmax(x, ref):
    return float(np.max(np.abs(np.asarray(x) - np.asarray(ref))) / np.max(np.abs(np.asarray(ref))))


@eqx.filter_jit
def matrices(plate, modes, points=None):
    """`(M, K)` compiled (eager dispatch of the einsums is slow on a loaded machine)."""
    return plate.mass_matrix(modes, points=points), plate.stiffness_matrix(modes, points=points)


@eqx.filter_jit
def frequencies(plate, modes):
    """Natural frequencies in vacuo, rad/s: `K x = omega^2 M x` through the Cholesky
    factor of `M` (differentiable)."""
    m, k = plate.mass_matrix(modes), plate.stiffness_matrix(modes)
    low = jnp.linalg.cholesky(m)
    y = jsl.solve_triangular(low, k, lower=True)
    s = jsl.solve_triangular(low, y.T, lower=True)
    return jnp.sqrt(jnp.linalg.eigvalsh(0.5 * (s + s.T)))


@pytest.mark.parametrize("modes", [3, (4, 2)])
def test_zero_coefficients_are_the_uniform_plate(modes):
    for shape in [(1, 1), (3, 2)]:  # zeros of any shape
        p = vplate(np.zeros(shape))
        m, k = matrices(p, modes)
        assert relmax(m, PLATE.mass_matrix(modes)) < 1e-12
        assert relmax(k, PLATE.stiffness_matrix(modes)) < 1e-12
        for name in ("h", "D", "mass_per_area", "a", "b"):
            np.testing.assert_allclose(getattr(p, name), getattr(PLATE, name), rtol=1e-15)
        np.testing.assert_allclose(p.membrane_stiffness(), PLATE.membrane_stiffness(),
                                   rtol=1e-15)


def test_c00_is_a_uniform_plate_of_scaled_thickness():
    t = 0.3
    p = vplate([[t, 0.0], [0.0, 0.0]])
    ref = jp.Plate(a=A, b=B, h=H0 * (1 + t), E=E, nu=NU, rho=RHO)
    modes = (3, 2)
    m, k = matrices(p, modes)
    assert relmax(m, ref.mass_matrix(modes)) < 1e-12
    assert relmax(k, ref.stiffness_matrix(modes)) < 1e-12
    np.testing.assert_allclose(p.h, ref.h, rtol=1e-15)
    np.testing.assert_allclose(p.D, ref.D, rtol=1e-14)
    np.testing.assert_allclose(p.mass_per_area, ref.mass_per_area, rtol=1e-15)
    np.testing.assert_allclose(p.membrane_stiffness(), ref.membrane_stiffness(), rtol=1e-14)
    np.testing.assert_allclose(np.sort(frequencies(p, modes)),
                               np.sort(ref.dry_frequencies(modes)), rtol=1e-12)


def _energy_integrand(i, j, k, m, thickness):
    """`D(x, y) [w_xx v_xx + w_yy v_yy + nu (w_xx v_yy + w_yy v_xx) + 2 (1 - nu) w_xy v_xy]`
    for `w = psi_ij`, `v = psi_km`, written out from the mode shapes (scipy's
    `dblquad` calls it as `f(y, x)`)."""
    ai, bj, ak, bm = i * np.pi / A, j * np.pi / B, k * np.pi / A, m * np.pi / B

    def f(y, x):
        d = E * thickness(x, y) ** 3 / (12 * (1 - NU**2))
        sw = np.sin(ai * x) * np.sin(bj * y)
        sv = np.sin(ak * x) * np.sin(bm * y)
        w_xx, w_yy = -ai**2 * sw, -bj**2 * sw
        v_xx, v_yy = -ak**2 * sv, -bm**2 * sv
        w_xy = ai * bj * np.cos(ai * x) * np.cos(bj * y)
        v_xy = ak * bm * np.cos(ak * x) * np.cos(bm * y)
        return d * (w_xx * v_xx + w_yy * v_yy + NU * (w_xx * v_yy + w_yy * v_xx)
                    + 2 * (1 - NU) * w_xy * v_xy)

    return f


def test_linear_taper_against_scipy_dblquad():
    # h = h0 (1 + t (2x/a - 1)): a wedge, 0.6 h0 to 1.4 h0 along the flow.
    t = 0.4
    p = vplate([[0.0], [t]])

    def thickness(x, y):
        return H0 * (1 + t * (2 * x / A - 1))

    xs, ys = np.array([0.1, 0.35, 0.6]), np.array([0.05, 0.2, 0.3])
    np.testing.assert_allclose(p.thickness(xs, ys), thickness(xs, ys), rtol=1e-14)
    modes = (2, 2)  # index (i - 1) 2 + (j - 1)
    m, k = (np.asarray(x) for x in matrices(p, modes))
    opts = {"epsabs": 0.0, "epsrel": 1e-12}
    for (i, j), (kk, mm) in [((1, 1), (1, 1)), ((1, 1), (2, 1)), ((2, 2), (1, 2)),
                             ((2, 1), (2, 1))]:
        p_, q_ = (i - 1) * 2 + j - 1, (kk - 1) * 2 + mm - 1
        k_ref = integrate.dblquad(_energy_integrand(i, j, kk, mm, thickness), 0, A, 0, B,
                                  **opts)[0]
        m_ref = integrate.dblquad(
            lambda y, x: RHO * thickness(x, y) * np.sin(i * np.pi * x / A)
            * np.sin(j * np.pi * y / B) * np.sin(kk * np.pi * x / A)
            * np.sin(mm * np.pi * y / B), 0, A, 0, B, **opts)[0]
        np.testing.assert_allclose(k[p_, q_], k_ref, rtol=1e-10, atol=1e-10 * abs(k[0, 0]))
        np.testing.assert_allclose(m[p_, q_], m_ref, rtol=1e-10, atol=1e-10 * abs(m[0, 0]))
    # The taper couples (1,1) with (2,1) (odd in x), but not with (1,2) (y-parity).
    assert abs(k[0, 2]) > 1e-3 * k[0, 0] and abs(m[0, 2]) > 1e-3 * m[0, 0]
    assert abs(k[0, 1]) < 1e-13 * k[0, 0] and abs(m[0, 1]) < 1e-13 * m[0, 0]
    # One mode: the Galerkin frequency is the Rayleigh quotient of psi_11.
    np.testing.assert_allclose(frequencies(p, 1)[0] ** 2, k[0, 0] / m[0, 0], rtol=1e-13)


def test_quadrature_doubling_changes_nothing():
    p = vplate(COEFFS)
    for modes in [(3, 2), (6, 1)]:
        nx, ny = (modes, modes) if isinstance(modes, int) else modes
        q = (quadrature_points(nx, 6), quadrature_points(ny, 6))
        m, k = matrices(p, modes)
        m2, k2 = matrices(p, modes, (2 * q[0], 2 * q[1]))
        assert relmax(m2, m) < 1e-12 and relmax(k2, k) < 1e-12
        # ... and the rule is not wastefully generous: too few points show.
        _, k_few = matrices(p, modes, (q[0] // 3, q[1] // 3))
        assert relmax(k_few, k) > 1e-9


def test_symmetric_thickness_decouples_parities():
    # Even Legendre degrees only in x: h symmetric about x = a/2; odd in y allowed.
    c = np.array([[0.1, 0.2], [0.0, 0.0], [0.15, -0.1]])
    p = vplate(c)
    modes = (4, 3)
    i = np.repeat(np.arange(1, 5), 3)  # streamwise mode number of each basis index
    j = np.tile(np.arange(1, 4), 4)
    m, k = (np.asarray(x) for x in matrices(p, modes))
    odd_even_x = (i[:, None] + i[None, :]) % 2 == 1
    assert np.max(np.abs(k[odd_even_x])) < 1e-13 * np.max(np.abs(k))
    assert np.max(np.abs(m[odd_even_x])) < 1e-13 * np.max(np.abs(m))
    # The odd-in-y coefficient couples parities in y; the even-x ones couple i with i + 2.
    odd_even_y = (j[:, None] + j[None, :]) % 2 == 1
    assert np.max(np.abs(k[odd_even_y & ~odd_even_x])) > 1e-3 * np.max(np.abs(k))
    same_parity_off = (~odd_even_x) & (i[:, None] != i[None, :])
    assert np.max(np.abs(m[same_parity_off])) > 1e-3 * np.max(np.abs(m))
    # Symmetric and positive definite.
    np.testing.assert_allclose(k, k.T, rtol=0, atol=1e-13 * np.max(np.abs(k)))
    assert np.all(np.linalg.eigvalsh(k) > 0) and np.all(np.linalg.eigvalsh(m) > 0)


def test_frequencies_converge_from_above():
    # Nested sine bases: Rayleigh-Ritz eigenvalues decrease monotonically to the limit.
    p = vplate(COEFFS)
    freqs = [np.asarray(frequencies(p, n)) for n in (2, 3, 4, 6)]
    for coarse, fine in zip(freqs, freqs[1:]):
        n = len(coarse)
        assert np.all(fine[:n] <= coarse * (1 + 1e-13))
    # The first frequency is not the 1-mode value (the modes couple) and converges.
    diffs = [abs(f[0] - freqs[-1][0]) for f in freqs[:-1]]
    assert diffs[0] > 1e-4 * freqs[-1][0]
    assert diffs[0] > diffs[1] > diffs[2]


def test_mass_is_independent_of_the_higher_coefficients():
    # int h dA = h0 (1 + c00) a b: the P_k with k >= 1 integrate to zero.
    p = vplate(COEFFS)
    total = integrate.dblquad(lambda y, x: float(p.thickness(x, y)), 0, A, 0, B,
                              epsabs=0, epsrel=1e-12)[0]
    np.testing.assert_allclose(total, H0 * (1 + COEFFS[0, 0]) * A * B, rtol=1e-11)
    np.testing.assert_allclose(p.mass_per_area, RHO * H0 * (1 + COEFFS[0, 0]), rtol=1e-15)
    # No derivative of the mean quantities with respect to the other coefficients.
    g = jax.grad(lambda c: vplate(c).mass_per_area + vplate(c).D)(jnp.asarray(COEFFS))
    assert np.all(np.asarray(g).reshape(-1)[1:] == 0.0) and float(g[0, 0]) > 0.0


def test_gradients_of_the_first_frequency_against_finite_differences():
    modes = (3, 2)

    def f1(coefficients, h0):
        plate = eqx.tree_at(lambda q: q.h, PLATE, h0)
        return frequencies(vplate(coefficients, plate), modes)[0]

    f1 = jax.jit(f1)
    c0 = jnp.asarray(COEFFS)
    gc, gh = jax.jit(jax.grad(f1, argnums=(0, 1)))(c0, PLATE.h)
    eps = 1e-5
    for idx in [(0, 0), (1, 0), (0, 2), (2, 1)]:
        e = np.zeros_like(COEFFS)
        e[idx] = eps
        fd = (f1(c0 + e, PLATE.h) - f1(c0 - e, PLATE.h)) / (2 * eps)
        np.testing.assert_allclose(gc[idx], fd, rtol=1e-6, atol=1e-6 * abs(float(gc[0, 0])))
    dh = 1e-7
    fd = (f1(c0, PLATE.h + dh) - f1(c0, PLATE.h - dh)) / (2 * dh)
    np.testing.assert_allclose(gh, fd, rtol=1e-6)
    # The tapers move material: the frequency depends on more than c00.
    assert abs(float(gc[1, 0])) > 1e-3 * abs(float(gc[0, 0]))

    # Geometry and material: a, b, E through the same matrices.
    @eqx.filter_jit
    def f_plate(plate):
        return frequencies(vplate(c0, plate), modes)[0]

    g = eqx.filter_jit(jax.grad(f_plate))(PLATE)
    for name, step in [("a", 1e-6), ("b", 1e-6), ("E", 1e4), ("nu", 1e-6), ("rho", 1e-3)]:
        up = eqx.tree_at(lambda q: getattr(q, name), PLATE, getattr(PLATE, name) + step)
        dn = eqx.tree_at(lambda q: getattr(q, name), PLATE, getattr(PLATE, name) - step)
        fd = (f_plate(up) - f_plate(dn)) / (2 * step)
        np.testing.assert_allclose(getattr(g, name), fd, rtol=1e-6)


def test_parameters_by_name_on_values_and_gradients():
    p = vplate(COEFFS[:2, :3])
    names = set(p.parameters())
    assert names == {"h", "a", "b", "E", "nu", "rho"} | {
        f"c_{k}_{m}" for k in range(2) for m in range(3)}
    assert float(p.parameters()["h"]) == H0 and float(p.parameters()["c_1_2"]) == COEFFS[1, 2]
    g = eqx.filter_jit(jax.grad(lambda q: q.stiffness_matrix(2)[0, 0]))(p)
    assert float(g.parameters()["c_1_0"]) == float(g.coefficients[1, 0]) != 0.0
    assert float(g.parameters()["h"]) == float(g.plate.h) > 0.0


@pytest.mark.parametrize(
    "coefficients",
    [[[-1.2]],  # negative everywhere
     [[0.0], [1.2]],  # a taper through zero: negative at x = 0
     [[0.0, 0.0], [0.0, 1.01]]],  # a twist negative at two corners only
)
def test_nonpositive_thickness_names_coefficients(coefficients):
    with pytest.raises(ValueError, match="`coefficients`"):
        vplate(coefficients)
    # Traced: the error is raised at run time (eqx.error_if).
    ok = vplate(np.zeros(np.shape(coefficients)))

    @jax.jit
    def stiffness(c):
        return eqx.tree_at(lambda q: q.coefficients, ok, c).checked().stiffness_matrix(1)

    stiffness(jnp.zeros(np.shape(coefficients)))  # fine
    with pytest.raises(Exception, match="coefficients"):
        stiffness(jnp.asarray(coefficients, dtype=float))


@pytest.mark.parametrize("coefficients", [[0.1, 0.2], np.zeros((1, 1, 1)), np.zeros((0, 2)),
                                          0.0, "0.1", [[float("nan")]]])
def test_bad_coefficients_name_the_argument(coefficients):
    with pytest.raises(ValueError, match="`coefficients`"):
        vplate(coefficients)


def test_plate_must_be_a_uniform_plate():
    with pytest.raises(ValueError, match="`plate`"):
        jp.VariableThicknessPlate(plate=vplate([[0.0]]), coefficients=[[0.0]])


# --- end to end, through jaxplate.Design / jaxplate.build ---------------------


def water_design(plate):
    return jp.Design(plate=plate, fluid=jp.PotentialFlow(circulation_modes=5))


@eqx.filter_jit
def water_numbers(plate):
    """Wet and dry frequencies, first divergence speed and mass ratio of a 3 x 3 model."""
    model = jp.build(water_design(plate), 3)
    return (model.natural_frequencies(), model.dry_frequencies(),
            model.divergence_speeds()[0], model.mass_ratio())


def test_zero_coefficients_reproduce_the_uniform_plate_in_water():
    ref = water_numbers(PLATE)
    got = water_numbers(vplate(np.zeros((2, 2))))
    for x, y, tol in zip(got, ref, (1e-12, 1e-12, 1e-10, 1e-15)):
        np.testing.assert_allclose(x, y, rtol=tol)
    # A taper at fixed mass changes the divergence speed (a test that could fail) and
    # the dry frequencies are those of the plate's own matrices.
    tapered = water_numbers(vplate([[0.0], [0.3]]))
    assert abs(float(tapered[2] / ref[2]) - 1) > 1e-3
    np.testing.assert_allclose(tapered[1], frequencies(vplate([[0.0], [0.3]]), 3), rtol=1e-12)
    np.testing.assert_allclose(tapered[3], ref[3], rtol=1e-15)


def test_divergence_speed_gradient_against_finite_differences():
    design = water_design(vplate(COEFFS[:2, :2]))

    @eqx.filter_jit
    def speed(d):
        return jp.build(d, (3, 2)).divergence_speeds()[0]

    g = eqx.filter_jit(jax.grad(speed))(design)
    gc = np.asarray(g.plate.coefficients)

    def shifted(path, step):
        return speed(eqx.tree_at(path, design, path(design) + step))

    eps = 1e-5
    for idx in [(0, 0), (1, 0), (1, 1)]:
        e = np.zeros(gc.shape)
        e[idx] = eps
        path = lambda d: d.plate.coefficients  # noqa: E731
        fd = (shifted(path, e) - shifted(path, -e)) / (2 * eps)
        np.testing.assert_allclose(gc[idx], fd, rtol=1e-6, atol=1e-6 * abs(gc[0, 0]))
    dh = 1e-7
    path = lambda d: d.plate.plate.h  # noqa: E731
    fd = (shifted(path, dh) - shifted(path, -dh)) / (2 * dh)
    np.testing.assert_allclose(g.plate.plate.h, fd, rtol=1e-6)
    # h0 scales the whole thickness field, so D(x, y) ~ h0^3 and the mass ~ h0; the
    # divergence speed (V^2 ~ D / (rho_w a^3), mass-independent) has elasticity 3/2.
    np.testing.assert_allclose(g.plate.plate.h * PLATE.h / speed(design), 1.5, rtol=1e-9)
    # Design.parameters names the derivatives: `h` is h0, `c_k_l` the coefficients.
    names = g.parameters()
    assert float(names["c_1_0"]) == gc[1, 0] and float(names["h"]) == float(g.plate.plate.h)


def test_scene_errors_name_the_scene_key():
    from jaxplate._app.scene import Scene

    with pytest.raises(ValueError, match="scene plate `thickness_coefficients`.*non-positive"):
        Scene.from_dict({"plate": {"thickness_coefficients": [[0.0, -1.5]]}}).design
