"""The default job's compiled programs carry no host callbacks (so JAX's persistent
compilation cache keeps them), and the callback-free forms compute what the lineax
forms did: the same values and derivatives, and the same failures."""

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx
import pytest

import jaxplate as jp
from jaxplate._analyses.critical import (
    _bordered,
    _borders,
    _finish,
    _lu_solve,
    _newton_history,
    _newton_step,
    _polish,
    _Residual,
    _Scaled,
    solve_critical_point,
)
from jaxplate._analyses.sensitivity import _system_adjoint
from jaxplate._analyses.stability import eigenvalue_sweep
from jaxplate._solution import result_name

NS = 2


@pytest.fixture(scope="module")
def model():
    return jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes=6), NS)


def _has_callback(fun, *args) -> bool:
    """Whether the compiled program of `fun(*args)` holds a host callback (a custom
    call into Python: `pure_callback` from `eqx.error_if`, `io_callback`, ...), which
    JAX does not write to the persistent cache. Looked for in the lowered module:
    lineax's solves are primitives that expand only when lowered."""
    text = eqx.filter_jit(fun).lower(*args).as_text()
    return "callback" in text


def _bordered_parts(seed=0, n=5):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))
    b = rng.normal(size=n) + 1j * rng.normal(size=n)
    c = rng.normal(size=n) + 1j * rng.normal(size=n)
    da = rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))
    return jnp.asarray(a), jnp.asarray(b), jnp.asarray(c), jnp.asarray(da)


def test_bordered_forms_agree_in_value_and_derivatives():
    a, b, c, da = _bordered_parts()

    def g(form, t):
        return _bordered(a + t * da, b, c, form)[0]

    for form in (False, True):
        # The defining property: [A b; c^H 0] [x; g] = [0; 1].
        gv, x = _bordered(a, b, c, form)
        np.testing.assert_allclose(a @ x + gv * b, 0.0, atol=1e-12)
        np.testing.assert_allclose(jnp.vdot(c, x), 1.0, rtol=1e-12)
    # Same values, the same derivative (forward and reverse) as the lineax form.
    values = [_bordered(a, b, c, f) for f in (False, True)]
    np.testing.assert_array_equal(values[0][0], values[1][0])
    np.testing.assert_array_equal(values[0][1], values[1][1])
    jvps = [jax.jvp(lambda t, f=f: g(f, t), (0.0,), (1.0,))[1] for f in (False, True)]
    np.testing.assert_allclose(jvps[1], jvps[0], rtol=1e-13)
    grads = [jax.grad(lambda t, f=f: g(f, t).real)(0.0) for f in (False, True)]
    np.testing.assert_allclose(grads[1], grads[0], rtol=1e-13)
    # Second derivative (the fold systems differentiate a derivative).
    second = [jax.jacfwd(jax.jacfwd(lambda t, f=f: g(f, t).real))(0.0) for f in (False, True)]
    np.testing.assert_allclose(second[1], second[0], rtol=1e-10)
    # Central finite difference of the callback-free form.
    h = 1e-6
    fd = (g(True, h) - g(True, -h)) / (2 * h)
    np.testing.assert_allclose(jvps[1], fd, rtol=1e-6)
    fd2 = (g(True, 1e-4).real - 2 * g(True, 0.0).real + g(True, -1e-4).real) / 1e-8
    np.testing.assert_allclose(second[1], fd2, rtol=1e-4)


def test_singular_solve_is_nan_where_lineax_raises():
    a = jnp.diag(jnp.array([1.0, 2.0, 0.0]))  # singular
    x = _lu_solve(a, jnp.array([1.0, 1.0, 1.0]))
    assert np.all(np.isnan(np.asarray(x)))
    # A regular one is exact.
    m = jnp.array([[2.0, 1.0], [1.0, 3.0]])
    np.testing.assert_allclose(_lu_solve(m, jnp.array([3.0, 4.0])), [1.0, 1.0], rtol=1e-15)
    # The lineax form's derivative raises where the callback-free one gives NaN.
    b = jnp.array([1.0, 0.0, 0.0])
    c = jnp.array([1.0, 0.0, 0.0])  # the bordered matrix is singular (rank 3 of 4)

    def g(form, t):
        return _bordered(a * (1 + t), b, c, form)[0]

    with pytest.raises(eqx.EquinoxRuntimeError):
        jax.block_until_ready(jax.jvp(lambda t: g(False, t), (0.0,), (1.0,)))
    assert np.isnan(float(jax.jvp(lambda t: g(True, t), (0.0,), (1.0,))[1]))


def _start(model, kind, v0, w0=0.0):
    system = model.system()
    scaled = _Scaled(system, jnp.asarray(v0))
    p0 = w0 / float(system.time_scale)
    one = jnp.ones(())
    y0 = jnp.stack([one]) if kind == "divergence" else jnp.stack([p0 * one, one])
    b, c = _borders(kind, y0, scaled)
    return scaled, y0, (scaled, b, c)


def test_newton_programs_carry_no_host_callback(model):
    solver = optx.Newton(rtol=1e-13, atol=1e-13)
    smap = jp.stability_map(model, 800.0, num=41)
    flutter = next(t for t in smap.transitions if t.kind == "coupled_mode_flutter")
    starts = {"divergence": (float(model.divergence_speeds()[0]), 0.0),
              "coupled_mode_flutter": (flutter.speed, flutter.frequency)}
    for kind, (v0, w0) in starts.items():
        scaled, y0, args = _start(model, kind, v0, w0)
        f = lambda yy, aa, fn: (fn(yy, aa), None)  # noqa: E731
        for free in (True, False):
            fn = _Residual(kind, callback_free=free)
            state = solver.init(lambda yy, aa, fn=fn: f(yy, aa, fn), y0, args, {},
                                jax.eval_shape(lambda fn=fn: fn(y0, args)), None, frozenset())
            # Not vacuous: the lineax form has one (its derivative's error check).
            assert _has_callback(_newton_step, fn, solver, y0, args, state) is not free
        fn = _Residual(kind)
        ok, steps = jnp.asarray(True), jnp.asarray(1)
        b, c = args[1], args[2]
        assert not _has_callback(_finish, fn, kind, y0, scaled, scaled, b, c, args, ok, steps)
        p0 = jnp.asarray(w0 / float(scaled.system.time_scale))
        assert not _has_callback(_system_adjoint, fn, scaled, p0)
    # The eigenvalue sweep's speeds are checked finite on the host.
    with pytest.raises(ValueError, match="speeds"):
        eigenvalue_sweep(model, np.array([100.0, np.nan]))


def test_callback_free_newton_matches_the_lineax_one(model):
    solver = optx.Newton(rtol=1e-13, atol=1e-13)
    smap = jp.stability_map(model, 800.0, num=41)
    for t in smap.transitions:
        kind = "divergence" if t.kind in ("divergence", "restabilisation") else (
            "coupled_mode_flutter")
        _, y0, args = _start(model, kind, t.speed, t.frequency)
        runs = [_newton_history(_Residual(kind, callback_free=f), solver, y0, args, 30)
                for f in (True, False)]
        assert runs[0][3] and runs[1][3]  # both converge
        np.testing.assert_array_equal(np.asarray(runs[0][0]), np.asarray(runs[1][0]))
        np.testing.assert_array_equal(runs[0][1], runs[1][1])
        assert runs[0][2] == runs[1][2]
        # The polishing steps from the converged point are root_find's.
        fn = _Residual(kind)
        y = jnp.asarray(runs[0][0])
        ref = optx.root_find(fn, solver, y, args=args, max_steps=30, throw=False).value
        np.testing.assert_array_equal(np.asarray(_polish(fn, solver, y, args, 30)),
                                      np.asarray(ref))


def test_failures_are_the_lineax_forms():
    # A start on a singular bordered system: the lineax form's derivative raises,
    # reported as singular_jacobian (the callback-free Newton fails, and hands over).
    model = jp.linear_model(jp.Plate(a=0.5, b=0.5, h=0.004, E=70e9, nu=0.3, rho=2700.0),
                            jp.PistonTheory(mach=2.0, aerodynamic_damping=False), 3)
    p = solve_critical_point(model, "coalescence_flutter", 19.98, 81.67)
    assert not bool(p.converged) and result_name(p.result) == "singular_jacobian"
    # Too few steps: max_steps_reached, as before.
    m2 = jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes=6), NS)
    vd = float(m2.divergence_speeds()[0])
    q = solve_critical_point(m2, "divergence", 0.7 * vd, max_steps=1)
    assert not bool(q.converged) and result_name(q.result) == "max_steps_reached"


def test_lineax_linear_solve_derivative_has_a_callback():
    # Why the callback-free form exists: lineax's derivative always checks (throw=True).
    m = jnp.array([[2.0, 1.0], [1.0, 3.0]])

    def f(t):
        return lx.linear_solve(lx.MatrixLinearOperator(m * t), jnp.ones(2), lx.LU(),
                               throw=False).value

    assert not _has_callback(f, jnp.asarray(1.0))
    assert _has_callback(lambda t: jax.jvp(f, (t,), (jnp.ones(()),))[1], jnp.asarray(1.0))


# Issue 11, item 3.4: a concrete isotropic plate's model is assembled by compiled
# programs (structure; scales of the system), the same to round-off.


def test_compiled_assembly_is_the_eager_one_and_checks_concrete_values():
    from jaxplate._models.linear import _compiled_structure, _structure
    from jaxplate._models.reduced import _compiled_scales, _scales

    plate = jp.Plate(a=0.7, h=0.003, nu=0.33)
    args = (jnp.asarray(0.02), (0.1, 1e-4), (jnp.asarray(-300.0), jnp.asarray(50.0)),
            jnp.array([0.3, 0.1]))
    for modes in (3, (4, 2)):
        for extra in ((None,) * 4, args):
            eager, compiled = _structure(plate, modes, *extra), _compiled_structure(
                plate, modes, *extra)
            for x, y in zip(eager, compiled, strict=True):
                if x is None:
                    assert y is None
                    continue
                scale = float(jnp.max(jnp.abs(x)))
                np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=0,
                                           atol=4e-16 * scale)
        model = jp.linear_model(plate, jp.PotentialFlow(circulation_modes=6), modes)
        for x, y in zip(_scales(model), _compiled_scales(model), strict=True):
            np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=1e-15)
        # The model built (compiled path) is the eager one, closed forms included:
        # Ms = rho h a b / 4 I, and the dry frequencies of the sine modes.
        dry = jp.linear_model(plate, None, modes)
        np.testing.assert_allclose(np.asarray(dry.mass),
                                   float(plate.rho * plate.h * plate.a * plate.b) / 4
                                   * np.eye(dry.size), rtol=1e-15, atol=0)
        nx, ny = (modes, modes) if isinstance(modes, int) else modes
        a, b, h, e, nu, rho = (float(getattr(plate, k)) for k in ("a", "b", "h", "E", "nu", "rho"))
        r, q = np.meshgrid(np.arange(1, nx + 1), np.arange(1, ny + 1), indexing="ij")
        omega = np.pi**2 * (r**2 / a**2 + q**2 / b**2) * np.sqrt(
            e * h**3 / (12 * (1 - nu**2)) / (rho * h))
        np.testing.assert_allclose(np.asarray(dry.natural_frequencies()),
                                   np.sort(omega.ravel()), rtol=1e-13)
    # The builders' value checks still apply to concrete inputs (made on the host
    # before the compiled assembly, whose builders see tracers).
    for kwargs, name in (({"damping_ratios": -0.1}, "damping_ratios"),
                         ({"rayleigh": (-1.0, 0.0)}, "rayleigh mass"),
                         ({"rayleigh": (0.0, -1.0)}, "rayleigh stiffness"),
                         ({"inplane_loads": (np.nan, 0.0)}, "Nx"),
                         ({"inplane_loads": (0.0, np.inf)}, "Ny"),
                         ({"damping_ratios": jnp.ones(3)}, "damping_ratios")):
        with pytest.raises(ValueError, match=name):
            jp.linear_model(plate, None, 2, **kwargs)
    # Traced (under jit and grad) the eager builders run, as before: the same values.
    f = jax.jit(lambda h: jp.linear_model(jp.Plate(h=h), None, 2, damping_ratios=0.02,
                                          inplane_loads=(100.0, 0.0)).stiffness)
    ref = jp.linear_model(jp.Plate(h=0.01), None, 2, damping_ratios=0.02,
                          inplane_loads=(100.0, 0.0)).stiffness
    np.testing.assert_allclose(np.asarray(f(0.01)), np.asarray(ref), rtol=1e-15)


def test_polish_never_steps_from_a_non_finite_iterate(model):
    # A failed solve's NaN iterate is returned as it is: stepping from it, the
    # lineax form of the defining system raises on its non-finite linear system.
    solver = optx.Newton(rtol=1e-13, atol=1e-13)
    _, y0, args = _start(model, "divergence", 400.0)
    nan = jnp.full_like(y0, jnp.nan)
    for callback_free in (True, False):
        out = _polish(_Residual("divergence", callback_free=callback_free), solver, nan,
                      args, 30)
        assert np.all(np.isnan(np.asarray(out)))
