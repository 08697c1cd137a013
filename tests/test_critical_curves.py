"""Two-parameter continuation of critical points (critical speed against a design
parameter) on the continuation engine, against exact scaling laws."""

import equinox as eqx
import numpy as np
import pytest

import jaxplate as jp
from jaxplate._solution import result_name

DESIGN = jp.Design(plate=jp.Plate(), fluid=jp.PotentialFlow(circulation_modes=6))
NS = 2


@pytest.fixture(scope="module")
def points():
    model = jp.build(DESIGN, NS)
    cps = jp.critical_points(model, 800.0, num=81)
    div = cps[0][1]
    flutter = [p for _, p in cps if p.kind == "coupled_mode_flutter"][0]
    assert div.kind == "divergence" and bool(div.converged) and bool(flutter.converged)
    return div, flutter


def test_divergence_speed_against_thickness_follows_h_to_the_three_halves(points):
    # Divergence is static: Ks ~ D ~ h^3 and Kf does not depend on h, so
    # V_div ~ h^(3/2) exactly.
    div, _ = points
    curve = jp.critical_curve(
        div, lambda h: eqx.tree_at(lambda d: d.plate.h, DESIGN, h), NS, 0.02, 0.01, 0.04)
    assert result_name(curve.result) == "successful"
    np.testing.assert_allclose(curve.parameter[[0, -1]], [0.01, 0.04], rtol=1e-12)
    assert curve.parameter.size > 5 and np.all(np.diff(curve.parameter) > 0)
    law = float(div.speed) * (curve.parameter / 0.02) ** 1.5
    np.testing.assert_allclose(curve.speed, law, rtol=1e-10)


def test_flutter_speed_at_fixed_mass_ratio_follows_h_to_the_three_halves(points):
    # lambda_f = rho_w V^2 a^3 / D depends only on the mass ratio rho_w a / (rho_p h)
    # (and geometry, nu): holding rho_p h fixed, V_f ~ sqrt(D) ~ h^(3/2) and the
    # flutter frequency ~ sqrt(D / (rho_p h)) ~ h^(3/2) exactly.
    _, flutter = points
    m = float(DESIGN.plate.rho * DESIGN.plate.h)

    def at(h):
        return eqx.tree_at(lambda d: (d.plate.h, d.plate.rho), DESIGN, (h, m / h))

    curve = jp.critical_curve(flutter, at, NS, 0.02, 0.015, 0.03)
    assert result_name(curve.result) == "successful"
    scale = (curve.parameter / 0.02) ** 1.5
    np.testing.assert_allclose(curve.speed, float(flutter.speed) * scale, rtol=1e-9)
    np.testing.assert_allclose(curve.frequency, float(flutter.frequency) * scale, rtol=1e-9)
    assert curve.to_dict()["kind"] == "coupled_mode_flutter"


def test_curve_needs_a_converged_point(points):
    div, _ = points
    with pytest.raises(ValueError, match="p_min <= p0 <= p_max"):
        jp.critical_curve(div, lambda h: DESIGN, NS, 0.02, 0.03, 0.04)
