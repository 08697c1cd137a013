import jax
import numpy as np
import pytest

import jaxplate as jp
from jaxplate._physics.kernels import _unit_matrix, hypersingular_matrix, panel_counts


@pytest.mark.parametrize("a, b, n1, n2", [(0.5, 0.5, 6, None), (1.0, 0.4, 5, 3)])
def test_symmetric_negative_definite(a, b, n1, n2):
    A = np.asarray(jp.hypersingular_matrix(a, b, n1, n2))
    n = n1 * (n2 or n1)
    assert A.shape == (n, n)
    np.testing.assert_allclose(A, A.T, rtol=0, atol=1e-15 * np.abs(A).max())
    assert np.linalg.eigvalsh(A).max() < 0


def test_condition_number_grows_about_linearly():
    # Symbol -|k|/2: eigenvalues spread like the largest wavenumber, ~ n1.
    conds = []
    ns = [4, 8, 16]
    for n in ns:
        ev = np.linalg.eigvalsh(np.asarray(jp.hypersingular_matrix(1.0, 1.0, n)))
        conds.append(ev.min() / ev.max())
    slope = np.polyfit(np.log(ns), np.log(conds), 1)[0]
    assert 0.8 < slope < 1.2


def test_exact_size_scaling():
    A1 = np.asarray(jp.hypersingular_matrix(0.6, 0.9, 4, 3))
    A2 = np.asarray(jp.hypersingular_matrix(0.6 * 3.7, 0.9 * 3.7, 4, 3))
    np.testing.assert_allclose(A2, 3.7 * A1, rtol=1e-13, atol=1e-15)


def test_parity_decoupling():
    n1, n2 = 5, 4
    A = np.asarray(jp.hypersingular_matrix(1.0, 0.7, n1, n2)).reshape(n1, n2, n1, n2)
    i = np.arange(1, n1 + 1)[:, None, None, None]
    j = np.arange(1, n2 + 1)[None, :, None, None]
    k = np.arange(1, n1 + 1)[None, None, :, None]
    m = np.arange(1, n2 + 1)[None, None, None, :]
    opposite = ((i + k) % 2 == 1) | ((j + m) % 2 == 1)
    assert np.all(A[opposite] == 0.0)
    assert np.all(A[~opposite] != 0.0)


def test_swapping_axes_transposes_the_modes():
    # A(a, b) with modes (i, j) equals A(b, a) with modes (j, i): an independent
    # geometric check of the two-triangle rule (different triangles do the work).
    n1, n2 = 4, 3
    A = np.asarray(jp.hypersingular_matrix(1.0, 0.45, n1, n2)).reshape(n1, n2, n1, n2)
    B = np.asarray(jp.hypersingular_matrix(0.45, 1.0, n2, n1)).reshape(n2, n1, n2, n1)
    np.testing.assert_allclose(A, B.transpose(1, 0, 3, 2), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("beta", [1.0, 0.08, 6.0])
def test_quadrature_converges_exponentially(beta):
    n = 6
    panels = panel_counts(beta)
    ref = np.asarray(_unit_matrix(np.float64(beta), n, n, 80, panels))
    orders = np.array([4, 7, 10, 13, 16, 24])
    errs = []
    for q in orders:
        A = np.asarray(_unit_matrix(np.float64(beta), n, n, int(q), panels))
        errs.append(np.abs(A - ref).max() / np.abs(ref).max())
    errs = np.array(errs)
    # Geometric decay until round-off: fit log(err) on the pre-round-off part.
    pre = errs > 1e-13
    assert pre.sum() >= 4
    slope = np.polyfit(orders[pre], np.log10(errs[pre]), 1)[0]
    assert slope < -0.4  # at least 0.4 digits per extra point, at every aspect ratio
    assert errs[-1] < 1e-12
    # The default order is at round-off.
    A = np.asarray(jp.hypersingular_matrix(1.0, beta, n))
    assert np.abs(A - ref).max() / np.abs(ref).max() < 1e-12


def test_default_order_reaches_round_off_n16():
    n = 16
    A = np.asarray(jp.hypersingular_matrix(1.0, 1.0, n))
    ref = np.asarray(jp.hypersingular_matrix(1.0, 1.0, n, order=4 * n + 20))
    assert np.abs(A - ref).max() / np.abs(ref).max() < 1e-12


def test_first_entry_against_direct_polar_quadrature():
    # A[(1,1),(1,1)] on the unit square from the weak form, by a plain numpy
    # tensor Gauss rule on the four quadrants with the correlations computed by
    # numerical (not closed-form) integration.
    x, w = np.polynomial.legendre.leggauss(60)
    t, wt = 0.5 * (x + 1), 0.5 * w

    def corr(f, g, u):  # int_u^1 f(x) g(x - u) dx for u >= 0
        xs = u + (1 - u) * t
        return (1 - u) * np.sum(wt * f(xs) * g(xs - u))

    s = lambda z: np.sin(np.pi * z)  # noqa: E731
    c = lambda z: np.pi * np.cos(np.pi * z)  # noqa: E731
    total = 0.0
    for lo, hi, rmax in ((0.0, np.pi / 4, lambda th: 1 / np.cos(th)),
                         (np.pi / 4, np.pi / 2, lambda th: 1 / np.sin(th))):
        for th, wth in zip(lo + (hi - lo) * t, (hi - lo) * wt):
            R = rmax(th)
            for r, wr in zip(R * t, R * wt):
                u, v = r * np.cos(th), r * np.sin(th)
                total += wth * wr * (corr(c, c, u) * corr(s, s, v) + corr(s, s, u) * corr(c, c, v))
    ref = -total / np.pi  # four quadrants times -(1/4 pi)
    A = np.asarray(jp.hypersingular_matrix(1.0, 1.0, 1))
    np.testing.assert_allclose(A[0, 0], ref, rtol=1e-11)


def test_differentiable_in_a_and_b():
    def f(a, b):
        return jp.hypersingular_matrix(a, b, 3)[0, 2] + jp.hypersingular_matrix(a, b, 3)[4, 4]

    ga, gb = jax.grad(f, argnums=(0, 1))(0.5, 0.8)
    e = 1e-6
    fa = (f(0.5 + e, 0.8) - f(0.5 - e, 0.8)) / (2 * e)
    fb = (f(0.5, 0.8 + e) - f(0.5, 0.8 - e)) / (2 * e)
    np.testing.assert_allclose(ga, fa, rtol=1e-7)
    np.testing.assert_allclose(gb, fb, rtol=1e-7)


def test_order_too_low_for_the_modes_is_refused_or_warned():
    # Order 20 at n1 = 32: the rule is far from converged (the matrix loses
    # negative definiteness); refused, as measured in `check_order`.
    bad = np.asarray(_unit_matrix(np.float64(1.0), 32, 32, 20, panel_counts(1.0)))
    assert np.linalg.eigvalsh(0.5 * (bad + bad.T)).max() > 0
    with pytest.raises(ValueError, match="`order` = 20 .* too low"):
        jp.hypersingular_matrix(1.0, 1.0, 32, order=20)
    # Between n + 1 and 2n + 5 points the error is measured above 1e-6: warned.
    n = 6
    ref = np.asarray(jp.hypersingular_matrix(1.0, 1.0, n))
    with pytest.warns(UserWarning, match="`order` = 9 .* low"):
        low = np.asarray(jp.hypersingular_matrix(1.0, 1.0, n, order=9))
    assert np.abs(low - ref).max() / np.abs(ref).max() > 1e-6
    ok = np.asarray(jp.hypersingular_matrix(1.0, 1.0, n, order=2 * n + 6))  # no warning
    assert np.abs(ok - ref).max() / np.abs(ref).max() < 1e-8
    with pytest.raises(ValueError, match="too low"):
        jp.hypersingular_matrix(1.0, 1.0, n, order=n)


def test_degenerate_side_lengths_are_a_value_error():
    for a, b in ((1e-300, 1.0), (1.0, 1e-300), (1.0, 1e4)):
        with pytest.raises(ValueError, match="aspect ratio b / a"):
            jp.hypersingular_matrix(a, b, 2)
    with pytest.raises(ValueError, match="aspect ratio"):
        jp.linear_model(jp.Plate(a=1e-300), jp.PotentialFlow(circulation_modes=4), 2)
    # 1/30 and 30 are in range.
    for beta in (1 / 30, 30.0):
        A = np.asarray(jp.hypersingular_matrix(1.0, beta, 3))
        assert np.linalg.eigvalsh(A).max() < 0


def test_traced_aspect_ratio_matches_concrete_and_vmaps():
    # The traced path (more panels, chosen without the value) agrees with the
    # concrete one to round-off, also batched over the aspect ratio.
    bs = np.array([0.3, 0.5, 1.7])
    traced = jax.vmap(lambda b: jp.hypersingular_matrix(0.5, b, 4, 3))(bs)
    for b, A in zip(bs, np.asarray(traced)):
        ref = np.asarray(jp.hypersingular_matrix(0.5, float(b), 4, 3))
        assert np.abs(A - ref).max() < 1e-13 * np.abs(ref).max()


def test_second_derivative_in_the_aspect_ratio():
    # The forward-mode rule is itself differentiable: d2A/db2 by jax against
    # central differences of the first derivative.
    def f(b):
        return jp.hypersingular_matrix(0.5, b, 3)[4, 4]

    d2 = jax.grad(jax.grad(f))(0.8)
    e = 1e-5
    fd = (jax.grad(f)(0.8 + e) - jax.grad(f)(0.8 - e)) / (2 * e)
    np.testing.assert_allclose(d2, fd, rtol=1e-6)


def test_first_call_inside_a_trace_caches_the_matrix_not_a_tracer():
    """Sides given as Python numbers inside a `jit` of something else: the cached
    unit matrix is computed there for the first time, yet must be a concrete array
    (read on the host; a cached tracer would leak into every later call)."""
    import equinox as eqx

    a, b, n1 = 0.5, 0.6125, 5  # an aspect ratio no other test uses: a cache miss
    inside = eqx.filter_jit(lambda s: s * hypersingular_matrix(a, b, n1))(2.0)
    outside = hypersingular_matrix(a, b, n1)  # a cache hit now
    np.testing.assert_allclose(np.asarray(inside), 2.0 * np.asarray(outside), rtol=1e-15)
    assert not isinstance(outside, jax.core.Tracer)
