import re
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp


def test_dry_frequencies_closed_form():
    # omega_rs = pi^2 (r^2/a^2 + s^2/b^2) sqrt(D/(rho h)), written out independently.
    a, b, h, E, nu, rho = 0.7, 0.4, 0.01, 7.0e10, 0.33, 2700.0
    plate = jp.Plate(a=a, b=b, h=h, E=E, nu=nu, rho=rho)
    D = E * h**3 / (12 * (1 - nu**2))
    ns = 3
    expected = [
        np.pi**2 * (r**2 / a**2 + s**2 / b**2) * np.sqrt(D / (rho * h))
        for r in range(1, ns + 1)
        for s in range(1, ns + 1)
    ]
    np.testing.assert_allclose(plate.dry_frequencies(ns), expected, rtol=1e-14)
    # ... and the structural matrices give the same spectrum.
    model = jp.linear_model(plate, None, ns)
    np.testing.assert_allclose(model.natural_frequencies(), np.sort(expected), rtol=1e-13)
    # Seed plate: first frequency 385.12 Hz.
    f11 = jp.Plate().dry_frequencies(1)[0] / (2 * np.pi)
    assert abs(float(f11) - 385.120) < 1e-2


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"h": -0.01}, "`h`"),
        ({"a": 0.0}, "`a`"),
        ({"b": float("nan")}, "`b`"),
        ({"E": -1.0}, "`E`"),
        ({"nu": 0.5}, "`nu`"),
        ({"nu": -1.2}, "`nu`"),
        ({"rho": float("inf")}, "`rho`"),
    ],
)
def test_bad_plate_inputs_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        jp.Plate(**kwargs)


def test_bad_fluid_and_mode_inputs():
    with pytest.raises(ValueError, match="`rho`"):
        jp.PotentialFlow(rho=-1.0)
    with pytest.raises(ValueError, match="`circulation_modes`"):
        jp.PotentialFlow(circulation_modes=0)
    with pytest.raises(ValueError, match="`modes`"):
        jp.linear_model(jp.Plate(), None, 0)
    with pytest.raises(ValueError, match="`modes`"):
        jp.linear_model(jp.Plate(), None, 2.5)
    with pytest.raises(ValueError, match="`fluid`"):
        jp.linear_model(jp.Plate(), "water", 2)
    with pytest.raises(ValueError, match="`n1`"):
        jp.hypersingular_matrix(1.0, 1.0, 0)
    with pytest.raises(ValueError, match="`b`"):
        jp.hypersingular_matrix(1.0, -1.0, 2)


def test_plate_is_differentiable_pytree():
    g = jax.grad(lambda p: p.D)(jp.Plate())
    h = 0.02
    assert jnp.allclose(g.h, 3 * 2e11 * h**2 / (12 * (1 - 0.3**2)), rtol=1e-14)
    assert g.a == 0.0


@pytest.mark.parametrize("name", ["h", "a", "E", "nu"])
def test_string_inputs_are_rejected(name):
    with pytest.raises(ValueError, match=f"`{name}` must be a real number"):
        jp.Plate(**{name: "0.02"})


def test_wrong_length_damping_ratios_name_the_argument():
    plate = jp.Plate()
    c = jp.linear_model(plate, None, 2, damping_ratios=[0.01, 0.02, 0.03, 0.04]).damping
    np.testing.assert_allclose(np.diag(c) / (2 * np.asarray(plate.dry_frequencies(2))
                                             * float(plate.mass_per_area) * 0.25 * 0.25),
                               [0.01, 0.02, 0.03, 0.04], rtol=1e-14)
    with pytest.raises(ValueError, match=r"`damping_ratios`.*shape \(4,\).*got shape \(3,\)"):
        jp.linear_model(plate, None, 2, damping_ratios=[0.01, 0.02, 0.03])


def test_inplane_loads_that_buckle_the_plate_at_rest_are_refused():
    # Square plate under Nx: buckles in (1,1) at Nx_cr = -4 pi^2 D / a^2
    # (Timoshenko & Gere 1961, sec. 9.2).
    plate = jp.Plate()
    n_cr = -4 * np.pi**2 * float(plate.D) / float(plate.a) ** 2
    below = jp.linear_model(plate, jp.PotentialFlow(circulation_modes=6), 2,
                            inplane_loads=(0.99 * n_cr, 0.0))
    assert np.all(np.isfinite(np.asarray(below.natural_frequencies())))
    assert np.isfinite(float(below.divergence_speeds()[0]))
    with pytest.raises(ValueError, match=r"`inplane_loads`.*buckles at \("
                       + re.escape(f"{n_cr:.6g}, 0)")):
        jp.linear_model(plate, None, 2, inplane_loads=(1.01 * n_cr, 0.0))

    def f(nx):
        return jp.linear_model(plate, None, 2, inplane_loads=(nx, 0.0)).natural_frequencies()

    assert np.all(np.isfinite(np.asarray(jax.jit(f)(0.99 * n_cr))))
    with pytest.raises(Exception, match="`inplane_loads` buckle the plate"):
        jax.jit(f)(1.01 * n_cr)


def test_float32_is_announced():
    # Without jax_enable_x64 the API computes in float32: building a model says so.
    with jax.enable_x64(False), pytest.warns(UserWarning, match="float32"):
        model = jp.linear_model(jp.Plate(), None, 2)
    assert model.mass.dtype == np.float32
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert jp.linear_model(jp.Plate(), None, 2).mass.dtype == np.float64
