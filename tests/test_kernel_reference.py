"""Two independent references for the hypersingular Galerkin matrix, checked
against each other, and jaxplate's matrix checked against them.

The references live in `kernel_reference.py` and share no code with jaxplate:
(a) real-space weak form with SciPy `dblquad`, (b) the Fourier symbol
`-|k|/2` with closed-form transforms of the modes.
"""

import math

import numpy as np
import pytest
from kernel_reference import (
    correlation_by_quad,
    derivative_correlation,
    fourier_entry,
    fourier_parseval_1d,
    sine_correlation,
    weak_form_entry_scipy,
)


@pytest.mark.parametrize("L", [0.5, 0.8])
@pytest.mark.parametrize("i, l", [(1, 1), (2, 2), (1, 3), (3, 1), (2, 5), (4, 1)])
def test_correlations_closed_form_match_their_definition(L, i, l):
    for u in np.linspace(-L, L, 17):
        s_ref = correlation_by_quad(L, i, l, u, derivative=False)
        c_ref = correlation_by_quad(L, i, l, u, derivative=True)
        assert abs(sine_correlation(L, i, l, u) - s_ref) <= 1e-13 * L
        scale = (i * math.pi / L) * (l * math.pi / L) * L
        assert abs(derivative_correlation(L, i, l, u) - c_ref) <= 1e-13 * scale


def test_correlation_at_zero_shift_is_the_inner_product():
    # c[s_i, s_l](0) = (L/2) delta_il, c[d_i, d_l](0) = (i pi/L)^2 (L/2) delta_il.
    L = 0.7
    for i in range(1, 5):
        for l in range(1, 5):
            expect_s = 0.5 * L if i == l else 0.0
            expect_c = (i * math.pi / L) ** 2 * 0.5 * L if i == l else 0.0
            assert abs(sine_correlation(L, i, l, 0.0) - expect_s) < 1e-15
            assert abs(derivative_correlation(L, i, l, 0.0) - expect_c) < 1e-12


@pytest.mark.parametrize("L, i, l", [(0.5, 1, 1), (0.8, 3, 3), (0.8, 1, 3), (0.5, 2, 4)])
def test_fourier_transform_normalisation_parseval(L, i, l):
    # (1/2pi) int conj(S_i) S_l dk = int_0^L sin sin dx = (L/2) delta_il.
    expect = 0.5 * L if i == l else 0.0
    assert abs(fourier_parseval_1d(L, i, l) - expect) < 1e-10 * L


# (a, b, (i, j, l, m), k-space cut-off in periods): square and a/b = 2,
# diagonal and off-diagonal pairs of equal parity. Cut-offs were chosen from
# the measured convergence of the Fourier route (error <= 5e-7 relative).
AGREEMENT_CASES = [
    (0.5, 0.5, (1, 1, 1, 1), 30.0),
    (0.5, 0.5, (2, 1, 2, 1), 30.0),
    (0.5, 0.5, (3, 3, 1, 1), 30.0),
    (0.5, 0.5, (1, 2, 3, 2), 30.0),
    (1.0, 0.5, (1, 1, 1, 1), 20.0),
    (1.0, 0.5, (2, 1, 2, 3), 20.0),
]


@pytest.mark.parametrize("a, b, entry, kmax_periods", AGREEMENT_CASES)
def test_real_space_and_fourier_references_agree(a, b, entry, kmax_periods):
    va, ea, msgs = weak_form_entry_scipy(a, b, *entry, full_output=True)
    assert msgs == []
    assert ea < 1e-9 * abs(va)
    vb = fourier_entry(a, b, *entry, kmax_periods=kmax_periods)
    assert abs(vb - va) < 1e-6 * abs(va), (va, vb)


def test_references_have_the_sign_and_scaling_of_the_model():
    # Diagonal entries of a negative definite matrix are negative, and
    # A(s a, s b) = s A(a, b) (the weak form has units of length).
    v1, _ = weak_form_entry_scipy(0.5, 0.8, 2, 1, 2, 1)
    v2, _ = weak_form_entry_scipy(1.5, 2.4, 2, 1, 2, 1)
    assert v1 < 0
    assert abs(v2 - 3.0 * v1) < 1e-12 * abs(v2)
    # Off-diagonal symmetry A[p, q] = A[q, p] from the real-space route.
    w1, _ = weak_form_entry_scipy(0.5, 0.8, 1, 2, 3, 4)
    w2, _ = weak_form_entry_scipy(0.5, 0.8, 3, 4, 1, 2)
    assert abs(w1 - w2) < 1e-12 * abs(w1)


@pytest.mark.parametrize(
    "entry", [(1, 1, 2, 1), (1, 1, 1, 2), (1, 2, 2, 1), (2, 3, 3, 3), (1, 1, 4, 3)]
)
def test_opposite_parity_entries_vanish(entry):
    a, b = 0.5, 0.8
    scale = abs(weak_form_entry_scipy(a, b, 1, 1, 1, 1)[0])
    va, _ = weak_form_entry_scipy(a, b, *entry)
    assert abs(va) < 1e-12 * scale
    vb = fourier_entry(a, b, *entry, kmax_periods=10.0)
    assert abs(vb) < 1e-12 * scale


def _sample_entries(n1, n2):
    """All diagonal entries plus off-diagonal ones of both parities, chosen so
    that swapping the roles of x and y would be noticed."""
    modes = [(i, j) for i in range(1, n1 + 1) for j in range(1, n2 + 1)]
    entries = [(p, p) for p in modes]
    rng = np.random.default_rng(0)
    off = [(p, q) for p in modes for q in modes if p < q]
    pick = rng.choice(len(off), size=min(len(off), 8), replace=False)
    entries += [off[k] for k in sorted(pick)]
    return entries


@pytest.mark.parametrize("n1, n2", [(3, None), (4, 2)])
def test_jaxplate_matrix_matches_real_space_reference(n1, n2):
    jaxplate = pytest.importorskip("jaxplate")
    if not hasattr(jaxplate, "hypersingular_matrix"):
        pytest.fail("jaxplate.hypersingular_matrix is not exported yet")
    a, b = 0.5, 0.8
    A = np.asarray(jaxplate.hypersingular_matrix(a, b, n1, n2))
    m2 = n1 if n2 is None else n2
    assert A.shape == (n1 * m2, n1 * m2)
    amax = np.max(np.abs(A))
    checked_nonzero = 0
    for (i, j), (l, m) in _sample_entries(n1, m2):
        p = (i - 1) * m2 + (j - 1)
        q = (l - 1) * m2 + (m - 1)
        ref, err = weak_form_entry_scipy(a, b, i, j, l, m)
        if err >= 1e-11 * abs(ref) and not ((i + l) % 2 or (j + m) % 2):
            # Small off-diagonal entries: the summed dblquad estimate is
            # pessimistic at the default tolerance; tighten it (round-off
            # warnings at this level are expected and caught).
            ref, err = weak_form_entry_scipy(
                a, b, i, j, l, m, epsabs=1e-15, epsrel=1e-12
            )
        if (i + l) % 2 or (j + m) % 2:
            assert abs(A[p, q]) <= 1e-12 * amax, ((i, j, l, m), A[p, q])
            assert abs(A[q, p]) <= 1e-12 * amax, ((l, m, i, j), A[q, p])
        else:
            assert err < 1e-10 * abs(ref)
            assert abs(A[p, q] - ref) <= 1e-10 * abs(ref), ((i, j, l, m), A[p, q], ref)
            assert abs(A[q, p] - ref) <= 1e-10 * abs(ref), ((l, m, i, j), A[q, p], ref)
            checked_nonzero += 1
    assert checked_nonzero >= n1 * m2
