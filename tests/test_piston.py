"""First-order piston theory: matrices, signs, and Dowell's panel-flutter anchors.

Nondimensional form used by the independent references below (Dowell 1975):
time in `t0 = sqrt(rho_p h a^4 / D)`, chordwise modes `sin(m pi x / a)` of spanwise
index 1, so a mode block obeys `theta'' + g theta' + (diag(k4) + 2 lambda B) theta = 0`
with `k4_m = ((m pi)^2 + (pi a/b)^2)^2 + Rx (m pi)^2`, `B_mn = 2 m n / (m^2 - n^2)` for `m + n`
odd, and `g = ((M^2-2)/(M^2-1)) sqrt(lambda mu / beta)`.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp
from jaxplate._physics.fluid.piston import PistonTheory

PI = np.pi
# An aluminium skin panel: mu = rho a / (rho_p h) = 0.227 at sea-level density.
PLATE = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
UNDAMPED = PistonTheory(mach=2.0, aerodynamic_damping=False)


def _t0(plate):
    return float(np.sqrt(plate.mass_per_area * plate.a**4 / plate.D))


def _onset(plate, fluid, modes, lam_lo, lam_hi, *, rx=0.0, num=5):
    """First transition of `stability_map` on `[lam_lo, lam_hi]`, and its `lambda`.

    `rx` is the nondimensional in-plane load `Nx a^2 / D` (tension positive).
    """
    loads = None if rx == 0.0 else (rx * float(plate.D) / float(plate.a) ** 2, 0.0)
    model = jp.linear_model(plate, fluid, modes, inplane_loads=loads)
    smap = jp.stability_map(
        model,
        float(fluid.speed_for_lambda(plate, lam_hi)),
        v_min=float(fluid.speed_for_lambda(plate, lam_lo)),
        num=num,
    )
    t = smap.transitions[0]
    return float(fluid.dynamic_pressure_parameter(plate, t.speed)), t, model, smap


def _onset_2d(modes, lam_lo, lam_hi, rx=0.0, fluid=UNDAMPED, **kw):
    """`lambda_cr` of the 2-D panel at in-plane load `rx`, from a square plate.

    For spanwise index 1, `(k a)^4 = (m pi)^4 + 2 (m pi)^2 pi^2 (a/b)^2 + pi^4 (a/b)^4`:
    the cross term is an in-plane tension `2 pi^2 (a/b)^2` and the last term a shift
    of all `omega^2` (no effect on a coalescence). So
    `lambda_2D(rx) = lambda_plate(rx - 2 pi^2 (a/b)^2)` exactly.
    """
    return _onset(PLATE, fluid, modes, lam_lo, lam_hi, rx=rx - 2 * PI**2, **kw)


def _chordwise(n, rx=0.0, aspect=0.0):
    m = np.arange(1, n + 1)
    k4 = ((m * PI) ** 2 + (PI * aspect) ** 2) ** 2 + rx * (m * PI) ** 2
    mm, nn = m[:, None], m[None, :]
    odd = (mm + nn) % 2 == 1
    bx = np.where(odd, 2.0 * mm * nn / np.where(odd, mm**2 - nn**2, 1), 0.0)
    return k4, bx


def _reference_onset(n, aspect, *, mu=0.0, mach=2.0, lo=100.0, hi=1000.0):
    """Independent numpy onset of one chordwise block (spanwise index 1).

    Undamped (`mu = 0`): the first complex eigenvalue of `diag(k4) + 2 lambda B`
    (coalescence). Damped: the first eigenvalue of the companion matrix with
    positive real part. Bisection on `lambda` to 1e-13.
    """
    k4, bx = _chordwise(n, aspect=aspect)
    beta = np.sqrt(mach**2 - 1)
    f = (mach**2 - 2) / (mach**2 - 1)

    def unstable(lam):
        k = np.diag(k4) + 2 * lam * bx
        if mu == 0.0:
            ev = np.linalg.eigvals(k)
            return np.max(np.abs(ev.imag)) > 1e-9 * np.max(np.abs(ev))
        g = f * np.sqrt(lam * mu / beta)
        comp = np.block([[np.zeros((n, n)), np.eye(n)], [-k, -g * np.eye(n)]])
        return np.max(np.linalg.eigvals(comp).real) > 0

    assert not unstable(lo) and unstable(hi)
    while hi - lo > 1e-13 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return 0.5 * (lo + hi)


# --------------------------------------------------------------------------------------
# Matrices and signs


def _quadrature_load(plate, fluid, n, speed, theta, theta_dot, q=64):
    """`<psi_s, q>` of the pointwise piston-theory load, by Gauss-Legendre quadrature.

    `q = -(2 q_d / beta) (w_x + ((M^2-2)/(M^2-1)) w_t / U)`, written out from the
    physics with no use of jaxplate's basis matrices.
    """
    a, b = float(plate.a), float(plate.b)
    mach, rho = float(fluid.mach), float(fluid.rho)
    beta = np.sqrt(mach**2 - 1)
    f = (mach**2 - 2) / (mach**2 - 1) if fluid.aerodynamic_damping else 0.0
    xg, wg = np.polynomial.legendre.leggauss(q)
    x, wx = 0.5 * a * (xg + 1), 0.5 * a * wg
    y, wy = 0.5 * b * (xg + 1), 0.5 * b * wg
    i = np.arange(1, n + 1)[:, None]
    sx, dsx = np.sin(i * PI * x / a), (i * PI / a) * np.cos(i * PI * x / a)
    sy = np.sin(i * PI * y / b)
    c = theta.reshape(n, n)  # (i, j) at (i-1)*n + (j-1)
    cd = theta_dot.reshape(n, n)
    w_x = dsx.T @ c @ sy  # on the (x, y) grid
    w_t = sx.T @ cd @ sy
    qd = 0.5 * rho * speed**2
    load = -(2 * qd / beta) * (w_x + f * w_t / speed)
    return np.einsum("ix,jy,xy,x,y->ij", sx, sy, load, wx, wy).reshape(-1)


@pytest.mark.parametrize("damping", [True, False])
def test_matrices_are_the_projected_physical_load(damping):
    plate = jp.Plate(a=0.7, b=0.3, h=2e-3)
    fluid = PistonTheory(mach=2.5, rho=0.8, aerodynamic_damping=damping)
    n, speed = 4, 600.0
    fm = fluid.matrices(plate, n)
    rng = np.random.default_rng(0)
    th, thd = rng.standard_normal(n * n), rng.standard_normal(n * n)
    generalised = (
        -speed * np.asarray(fm.speed_damping) @ thd - speed**2 * np.asarray(fm.speed_stiffness) @ th
    )
    ref = _quadrature_load(plate, fluid, n, speed, th, thd)
    np.testing.assert_allclose(generalised, ref, rtol=1e-11, atol=1e-11 * np.abs(ref).max())
    kv, cv = np.asarray(fm.speed_stiffness), np.asarray(fm.speed_damping)
    # Aerodynamic stiffness is circulatory (skew), damping symmetric PSD, no added mass.
    assert np.abs(kv).max() > 0
    np.testing.assert_array_equal(kv + kv.T, 0.0)
    np.testing.assert_array_equal(cv, cv.T)
    assert np.all(np.linalg.eigvalsh(cv) >= 0)
    assert (np.linalg.eigvalsh(cv).min() > 0) == damping
    np.testing.assert_array_equal(np.asarray(fm.added_mass), 0.0)
    assert fm.conservative is False
    # Only equal spanwise and opposite-parity chordwise indices couple: d/dx keeps
    # the y factor (so spanwise blocks decouple) and B_mn = 0 for m + n even.
    i, j = np.divmod(np.arange(n * n), n)
    couples = (j[:, None] == j[None, :]) & ((i[:, None] + i[None, :]) % 2 == 1)
    np.testing.assert_array_equal(kv != 0, couples)


def test_load_pushes_a_face_tilted_into_the_flow_back():
    # w = sin(pi x / a) sin(pi y / b): the leading half rises into the flow (w_x > 0)
    # and is compressed, the trailing half expands. The load on mode (2, 1)
    # (positive on the leading half) is therefore negative.
    fm = UNDAMPED.matrices(PLATE, 2)
    q = -(300.0**2) * np.asarray(fm.speed_stiffness) @ np.eye(4)[0]
    assert q[2] < 0 and q[0] == 0 and q[1] == 0 and q[3] == 0


def test_aerodynamic_damping_sign_and_size():
    # C = c M with c = rho U F / (beta rho_p h): below coalescence every eigenvalue
    # has real part exactly -c/2 (damped for M > sqrt 2, growing for M < sqrt 2).
    for mach in (2.0, 1.3):
        fluid = PistonTheory(mach=mach)
        model = jp.linear_model(PLATE, fluid, 3)
        speed = float(fluid.speed_for_lambda(PLATE, 100.0))
        eigs = np.asarray(model.eigenvalues(speed))
        c = float(fluid.rho * speed * fluid.damping_factor / (fluid.beta * PLATE.mass_per_area))
        np.testing.assert_allclose(eigs.real, -c / 2, rtol=1e-9)
        assert (c > 0) == (mach > np.sqrt(2))


# --------------------------------------------------------------------------------------
# Coupled-mode flutter: Dowell's anchors


def test_two_modes_give_the_exact_critical_lambda():
    # Two chordwise modes: (k1 - W)(k2 - W) + (64/9) lambda^2 = 0 with B_12 = -4/3,
    # coalescing at lambda = (3/16)(k2 - k1): 45 pi^4/16 (2-D), 63 pi^4/16 (square).
    model = jp.linear_model(PLATE, UNDAMPED, 2)
    full = jp.stability_map(model, float(UNDAMPED.speed_for_lambda(PLATE, 600.0)), num=61)
    assert full.intervals[0].stable and full.intervals[0].v_from == 0.0
    for lam, t, m in [
        (*_onset(PLATE, UNDAMPED, 2, 200.0, 600.0)[:2], 63 * PI**4 / 16),
        (*_onset_2d(2, 200.0, 600.0)[:2], 45 * PI**4 / 16),
    ]:
        assert t.kind == "coalescence_flutter" and t.before == (0, 0) and t.after == (0, 2)
        assert abs(lam - m) / m < 1e-8
    lam, t, _, _ = _onset(PLATE, UNDAMPED, 2, 200.0, 600.0)
    assert full.transitions[0].kind == "coalescence_flutter"
    assert abs(full.transitions[0].speed - t.speed) < 1e-9 * t.speed
    # The pair merges at the mean of the two squared frequencies: (4 + 25) pi^4 / 2.
    np.testing.assert_allclose(t.frequency, np.sqrt(14.5) * PI**2 / _t0(PLATE), rtol=1e-8)


def test_inplane_tension_identity_and_the_wide_plate():
    # Two modes with in-plane load Rx: lambda_2D = (3/16)(15 pi^4 + 3 pi^2 Rx).
    for rx in (-10.0, 20.0):
        lam = _onset_2d(2, 150.0, 600.0, rx=rx)[0]
        exact = 3 / 16 * (15 * PI**4 + 3 * PI**2 * rx)
        assert abs(lam - exact) / exact < 1e-8
    # lambda_square(Rx) = lambda_2D(Rx + 2 pi^2), the 2-D value taken from a plate of
    # another aspect ratio (b = 2a: lambda_2D(R) = lambda_plate(R - pi^2 / 2)).
    wide2 = jp.Plate(a=0.5, b=1.0, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
    for rx in (-10.0, 20.0):
        sq = _onset(PLATE, UNDAMPED, 4, 300.0, 900.0, rx=rx)[0]
        via = _onset(wide2, UNDAMPED, 4, 300.0, 900.0, rx=rx + 2 * PI**2 - PI**2 / 2)[0]
        assert abs(sq - via) / sq < 1e-8
    # A very wide plate (b = 50 a) is a 2-D panel up to tension 2 pi^2 / 2500, which
    # raises lambda by about (d lambda / d Rx) 2 pi^2 / 2500 ~ 0.05.
    wide = jp.Plate(a=0.5, b=25.0, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
    lam_wide = _onset(wide, UNDAMPED, 4, 250.0, 600.0)[0]
    lam_2d = _onset_2d(4, 250.0, 600.0)[0]
    assert 0 < lam_wide - lam_2d < 0.1


@pytest.fixture(scope="module")
def convergence():
    """`lambda_cr` of the 2-D panel (2..7 chordwise modes) and the square (2..8).

    Eight modes make a 128 x 128 eigenproblem, the cost of this file: that one map
    searches only between the 6- and 7-mode values (alternation, checked below on
    2..7, puts it there; a value outside leaves no transition and fails).
    """
    panel, square = {}, {}
    for n in range(2, 8):
        lam_2d, t_2d, _, _ = _onset_2d(n, 250.0, 450.0)
        lam_sq, t_sq, _, _ = _onset(PLATE, UNDAMPED, n, 350.0, 650.0)
        assert t_2d.kind == "coalescence_flutter" and t_sq.kind == "coalescence_flutter"
        assert t_2d.before == (0, 0) and t_sq.before == (0, 0)
        panel[n], square[n] = lam_2d, lam_sq
    lam_sq, t_sq, _, _ = _onset(PLATE, UNDAMPED, 8, square[6], square[7])
    assert t_sq.kind == "coalescence_flutter" and t_sq.before == (0, 0)
    square[8] = lam_sq
    return panel, square


def test_critical_lambda_matches_an_independent_chordwise_model(convergence):
    # Full Ns x Ns basis, stability map in m/s, against a 1-D numpy model.
    panel, square = convergence
    for n, lam in panel.items():
        assert abs(lam - _reference_onset(n, 0.0)) / lam < 1e-8
    for n, lam in square.items():
        assert abs(lam - _reference_onset(n, 1.0)) / lam < 1e-8


def test_critical_lambda_converges_to_dowell(convergence):
    # Published (Dowell 1975): 343.3 (2-D), 512.6 (square); the limit of this basis
    # is 343.356 / 512.650 (24 modes, numpy reference), so the published digits are
    # reached within 0.06 by the mean of the last two counts.
    for values, published, last in ((convergence[0], 343.3, 0.1), (convergence[1], 512.6, 0.15)):
        ns = sorted(values)
        lam = np.array([values[n] for n in ns])
        # Convergence alternates (even counts below, odd above) with shrinking steps,
        # so consecutive counts bracket the limit.
        steps = np.diff(lam)
        assert np.all(steps[::2] > 0) and np.all(steps[1::2] < 0)
        assert np.all(np.diff(np.abs(steps)) < 0)
        assert abs(steps[-1]) < 0.4
        assert abs(0.5 * (lam[-1] + lam[-2]) - published) < 0.1
        assert abs(lam[-1] - published) < last
    assert abs(0.5 * (convergence[1][7] + convergence[1][8]) - 512.6) < 0.06


# --------------------------------------------------------------------------------------
# Aerodynamic damping: a generic Hopf


def _damped(mu, mach=2.0):
    return PistonTheory(mach=mach, rho=mu * float(PLATE.mass_per_area / PLATE.a))


def test_two_mode_hopf_closed_form():
    # Uniform damping g: a pair W of the undamped matrix gives s = -g/2 + sqrt(g^2/4 - W),
    # neutral when Im(W)^2 = g^2 Re(W), at frequency sqrt(Re W). Two modes, square:
    # (64/9) lam^2 - (F^2 mu Wm / beta) lam - dk^2 / 4 = 0, Wm = 14.5 pi^4, dk = 21 pi^4.
    mu, mach = 0.1, 2.0
    fluid = _damped(mu, mach)
    np.testing.assert_allclose(fluid.mass_ratio(PLATE), mu, rtol=1e-14)
    beta, f = np.sqrt(mach**2 - 1), (mach**2 - 2) / (mach**2 - 1)
    wm, dk = 14.5 * PI**4, 21 * PI**4
    p = f**2 * mu * wm / beta
    exact = (p + np.sqrt(p**2 + 64 / 9 * dk**2)) / (128 / 9)
    lam, t, model, _ = _onset(PLATE, fluid, 2, 300.0, 600.0)
    assert t.kind == "hopf" and t.before == (0, 0) and t.after == (0, 2)
    assert abs(_reference_onset(2, 1.0, mu=mu) - exact) / exact < 1e-11
    # stability_map brackets the count change (Re(s) > 1e-6 omega_11, ~1e-7 above the
    # neutral point) and finishes it by Newton on the Hopf system: the neutral point.
    assert abs(lam - exact) / exact < 1e-12
    assert lam > 63 * PI**4 / 16 + 1.0
    np.testing.assert_allclose(t.frequency, np.sqrt(wm) / _t0(PLATE), rtol=1e-6)
    # At the exact neutral speed the critical pair sits on the axis at sqrt(Wm) / t0.
    eigs = np.asarray(model.eigenvalues(float(fluid.speed_for_lambda(PLATE, exact))))
    crit = eigs[np.argmax(eigs.real)]
    assert abs(crit.real) < 1e-9 * abs(crit.imag)
    np.testing.assert_allclose(abs(crit.imag), np.sqrt(wm) / _t0(PLATE), rtol=1e-10)
    # A generic Hopf: the growth rate crosses zero linearly (a collision of the
    # undamped model has none below onset and grows like a square root above).
    v_h, d = float(fluid.speed_for_lambda(PLATE, exact)), 1e-6
    growth = [np.max(np.asarray(model.eigenvalues(v_h * (1 + s * d))).real) for s in (-1, 1)]
    assert growth[0] < 0 < growth[1]
    np.testing.assert_allclose(-growth[0], growth[1], rtol=1e-3)


def test_hopf_converges_to_coupled_mode_flutter_as_mu_vanishes():
    n = 6
    lam_cr = _onset(PLATE, UNDAMPED, n, 400.0, 650.0)[0]
    lams = []
    for mu in (0.1, 0.05, 0.025):
        lam, t, model, _ = _onset(PLATE, _damped(mu), n, 400.0, 650.0)
        assert t.kind == "hopf"
        assert abs(lam - _reference_onset(n, 1.0, mu=mu)) / lam < 1e-6
        # The eigenvalue on the axis at onset carries the transition's frequency.
        eigs = np.asarray(model.eigenvalues(t.speed))
        crit = eigs[np.argmax(eigs.real)]
        assert abs(crit.real) < 1e-6 * abs(crit.imag)
        assert np.sort(eigs.real)[-3] < -1e-3 * abs(crit.imag)
        np.testing.assert_allclose(abs(crit.imag), t.frequency, rtol=1e-6)
        lams.append(lam)
    excess = np.array(lams) - lam_cr
    # Above the undamped value, shrinking linearly in mu (g^2 ~ mu lambda).
    assert np.all(excess > 0) and np.all(np.diff(excess) < 0)
    ratios = excess[:-1] / excess[1:]
    np.testing.assert_allclose(ratios, 2.0, rtol=0.05)


# --------------------------------------------------------------------------------------
# Helpers, inputs, gradients


def test_lambda_speed_and_mass_ratio_helpers():
    fluid = PistonTheory(mach=3.0, rho=0.4)
    speed = float(fluid.speed_for_lambda(PLATE, 512.6))
    np.testing.assert_allclose(fluid.dynamic_pressure_parameter(PLATE, speed), 512.6, rtol=1e-14)
    lam = 0.4 * speed**2 * 0.5**3 / (np.sqrt(8.0) * float(PLATE.D))
    np.testing.assert_allclose(lam, 512.6, rtol=1e-13)
    np.testing.assert_allclose(fluid.mass_ratio(PLATE), 0.4 * 0.5 / 2.7, rtol=1e-14)
    model = jp.linear_model(PLATE, fluid, 2)
    np.testing.assert_allclose(model.mass_ratio(), fluid.mass_ratio(PLATE), rtol=1e-14)
    np.testing.assert_allclose(model.dynamic_pressure_parameter(speed), 512.6, rtol=1e-14)
    # Two faces: the model with 2 rho.
    two = PistonTheory(mach=3.0, rho=0.4, one_sided=False).matrices(PLATE, 3)
    one = PistonTheory(mach=3.0, rho=0.8).matrices(PLATE, 3)
    np.testing.assert_allclose(two.speed_stiffness, one.speed_stiffness, rtol=1e-15)
    np.testing.assert_allclose(two.speed_damping, one.speed_damping, rtol=1e-15)


def test_gradients_with_respect_to_mach_and_density():
    def scalar(mach, rho):
        fluid = PistonTheory(mach=mach, rho=rho)
        fm = fluid.matrices(PLATE, 2)
        return (
            jnp.sum(fm.speed_damping)
            + fm.speed_stiffness[2, 0]
            + fluid.speed_for_lambda(PLATE, 300.0) * 1e-3
        )

    g = jax.grad(scalar, argnums=(0, 1))(2.2, 1.1)
    for k, x in enumerate((2.2, 1.1)):
        h = 1e-6 * x
        args = [2.2, 1.1]
        hi, lo = list(args), list(args)
        hi[k] += h
        lo[k] -= h
        fd = (scalar(*hi) - scalar(*lo)) / (2 * h)
        np.testing.assert_allclose(g[k], fd, rtol=1e-7)
    assert float(g[0]) != 0 and float(g[1]) != 0


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(mach=1.0), "mach"),
        (dict(mach=0.8), "mach"),
        (dict(mach=float("nan")), "mach"),
        (dict(mach=float("inf")), "mach"),
        (dict(mach=[2.0, 3.0]), "mach"),
        (dict(mach=2.0, rho=0.0), "rho"),
        (dict(mach=2.0, rho=-1.0), "rho"),
        (dict(mach=2.0, rho=float("nan")), "rho"),
        (dict(mach=2.0, aerodynamic_damping=1), "aerodynamic_damping"),
        (dict(mach=2.0, one_sided="yes"), "one_sided"),
    ],
)
def test_bad_inputs_raise(kwargs, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        PistonTheory(**kwargs)


def test_bad_uses_raise():
    fluid = PistonTheory(mach=2.0)
    with pytest.raises(ValueError, match="`lam`"):
        fluid.speed_for_lambda(PLATE, -1.0)
    with pytest.raises(ValueError, match="`modes`"):
        fluid.matrices(PLATE, 0)
    # No symmetric divergence problem for a circulatory load.
    with pytest.raises(ValueError, match="conservative"):
        jp.linear_model(PLATE, fluid, 2).divergence_speeds()


def test_vmap_over_mach_and_float32_smoke():
    kv = jax.vmap(lambda m: PistonTheory(mach=m).matrices(PLATE, 2).speed_stiffness[2, 0])(
        jnp.array([2.0, 3.0])
    )
    np.testing.assert_allclose(kv, 1.225 / np.sqrt([3.0, 8.0]) * 4 / 3 * 0.25, rtol=1e-14)
    with jax.enable_x64(False), pytest.warns(UserWarning, match="float32"):
        plate = jp.Plate(a=0.5, b=0.5, h=1e-3, E=7e10, nu=0.3, rho=2700.0)
        fluid = PistonTheory(mach=2.0, aerodynamic_damping=False)
        model = jp.linear_model(plate, fluid, 2)
        speed = float(fluid.speed_for_lambda(plate, 63 * PI**4 / 16))
        below = np.asarray(model.eigenvalues(0.98 * speed))
        above = np.asarray(model.eigenvalues(1.02 * speed))
    assert below.dtype == np.complex64
    assert np.max(below.real) < 1e-3 * np.max(np.abs(below)) < np.max(above.real)


@pytest.mark.parametrize("damping", [True, False])
def test_host_and_traced_closed_forms_agree(damping):
    # Concrete inputs are evaluated in NumPy on the host (no compiled program), traced
    # ones by XLA: the same operations in the same order.
    plate = jp.Plate(a=0.5, b=0.3, h=1.2e-3, E=7e10, nu=0.3, rho=2700.0)
    air = PistonTheory(mach=1.7, rho=0.41, aerodynamic_damping=damping)
    speeds = np.array([0.0, 213.5, 418.25])

    def forms(plate, air, speeds):
        m = air.matrices(plate, (3, 2))
        return (plate.D, plate.mass_per_area, air.beta, air.damping_factor,
                air.dynamic_pressure_parameter(plate, speeds),
                air.speed_for_lambda(plate, 512.5), air.mass_ratio(plate),
                m.speed_stiffness, m.speed_damping, m.added_mass)

    host = forms(plate, air, speeds)
    traced = jax.jit(forms)(plate, air, speeds)
    for h, t in zip(host, traced):
        assert isinstance(h, jax.Array)
        np.testing.assert_allclose(np.asarray(h), np.asarray(t), rtol=1e-15, atol=0.0)
    # and the closed forms themselves
    d = 7e10 * 1.2e-3**3 / (12 * (1 - 0.09))
    beta = np.sqrt(1.7**2 - 1)
    np.testing.assert_allclose(host[0], d, rtol=1e-15)
    np.testing.assert_allclose(host[4], 0.41 * speeds**2 * 0.125 / (beta * d), rtol=1e-15)
    np.testing.assert_allclose(host[5], np.sqrt(512.5 * beta * d / (0.41 * 0.125)), rtol=1e-15)
