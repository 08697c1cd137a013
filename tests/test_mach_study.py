"""`mach_study`: the onset against the Mach number at fixed gas density and speed of
sound (piston theory, 2 x 2 modes), against closed forms and its own scaling law."""

import numpy as np
import pytest
from helpers import ALU

import jaxplate as jp


def _kappa(mach):
    """The Mach factor of piston theory's damping, `((M^2 - 2)/(M^2 - 1))^2 / beta`."""
    return ((mach**2 - 2) / (mach**2 - 1)) ** 2 / np.sqrt(mach**2 - 1)


def _lambda(rho, speed, mach):
    return rho * speed**2 * ALU.a**3 / (np.sqrt(mach**2 - 1) * float(ALU.D))


def test_undamped_onset_is_independent_of_mach_and_crosses_in_closed_form():
    # Without aerodynamic damping the nondimensional problem has no Mach number:
    # lambda_cr = 63 pi^4 / 16 on 2 x 2 modes at every M.
    air = jp.PistonTheory(mach=2.0, rho=0.54, aerodynamic_damping=False)
    machs, c = np.array([1.8, 2.2, 2.6]), 125.0
    out = jp.mach_study(jp.Design(ALU, air), machs, 2, c)
    np.testing.assert_allclose(out["lambda_cr"], 63 * np.pi**4 / 16, rtol=1e-8)
    assert list(out["kind"]) == ["coalescence_flutter"] * 3
    lam = _lambda(0.54, machs * c, machs)
    np.testing.assert_allclose(out["lambda"], lam, rtol=1e-10)
    margin = lam - 63 * np.pi**4 / 16
    i = int(np.flatnonzero(np.diff(np.sign(margin)))[0])
    expected = machs[i] - margin[i] * (machs[i + 1] - machs[i]) / (margin[i + 1] - margin[i])
    np.testing.assert_allclose(out["critical_mach"], expected, rtol=1e-8)
    # Stable below the crossing; past it no Hopf point, so no predicted cycle.
    assert out["max_deflection"][0] == 0.0 and np.isnan(out["max_deflection"][-1])


def test_damped_onset_depends_on_mach_only_through_the_damping_factor():
    # lambda_cr(M, mu) = f(mu kappa(M)): M = 3 at density rho equals M = 2 at
    # density rho kappa(3) / kappa(2), and differs from M = 2 at rho.
    air = jp.PistonTheory(mach=2.0, rho=0.54)
    out = jp.mach_study(jp.Design(ALU, air), [2.0, 3.0], 2, 115.0,
                        boundary_machs=[3.0], mass_ratios=(0.08, 0.12))
    assert list(out["kind"]) == ["hopf", "hopf"]
    rho2 = 0.54 * _kappa(3.0) / _kappa(2.0)
    lin = jp.build(jp.Design(ALU, jp.PistonTheory(mach=2.0, rho=rho2)), 2)
    p = [p for _, p in jp.critical_points(lin, 500.0, num=41) if p is not None][0]
    same = float(lin.dynamic_pressure_parameter(float(p.speed)))
    np.testing.assert_allclose(out["lambda_cr"][1], same, rtol=1e-8)
    assert abs(out["lambda_cr"][1] / out["lambda_cr"][0] - 1) > 1e-5
    # M = 3 at 345 m/s is past its onset: a supercritical cycle of finite size.
    assert out["lambda"][1] > out["lambda_cr"][1] and out["max_deflection"][1] > 0
    assert out["lambda"][0] < out["lambda_cr"][0] and out["max_deflection"][0] == 0.0
    # The Hopf boundary over the mass ratio at M = 3: a point of it against a direct
    # solve at that mass ratio.
    (b,) = out["boundary"]
    assert b["result"] == "successful"
    assert b["mass_ratio"].min() <= 0.08 + 1e-9 and b["mass_ratio"].max() >= 0.12 - 1e-9
    k = len(b["mass_ratio"]) // 3
    mu = float(b["mass_ratio"][k])
    air3 = jp.PistonTheory(mach=3.0, rho=mu * ALU.rho * ALU.h / ALU.a)
    lin3 = jp.build(jp.Design(ALU, air3), 2)
    p3 = [p for _, p in jp.critical_points(lin3, 500.0, num=41) if p is not None][0]
    np.testing.assert_allclose(b["lambda_cr"][k],
                               float(lin3.dynamic_pressure_parameter(float(p3.speed))),
                               rtol=1e-7)


def test_bad_input_names_the_argument():
    with pytest.raises(ValueError, match="PistonTheory"):
        jp.mach_study(jp.Design(ALU, jp.PotentialFlow()), [2.0], 2, 340.0)
    with pytest.raises(ValueError, match="sound_speed"):
        jp.mach_study(jp.Design(ALU, jp.PistonTheory(mach=2.0)), [2.0], 2, -1.0)
