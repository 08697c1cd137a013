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


def test_fold_on_the_downward_run_is_indexed_on_the_joined_branch():
    # A (3, 1)-mode strip at a = 1.4: a flutter interval ends (flutter_end) and the
    # next begins a few m/s higher. As b/a falls the stable gap between them closes:
    # the two roots of the fold system merge, a fold of the critical curve in b/a,
    # reached by the downward run. An event between points k and k + 1 of the joined
    # branch must lie where the parameter's tangent component changes sign there,
    # and a minimum of b/a lies at or below both neighbours.
    design = jp.Design(plate=jp.Plate(a=1.4), fluid=jp.PotentialFlow(circulation_modes=6))
    model = jp.build(design, (3, 1))
    end = [p for t, p in jp.critical_points(model, 520.0, num=201)
           if t.kind == "flutter_end"][0]
    assert bool(end.converged)

    def at(ratio):
        return eqx.tree_at(lambda d: d.plate.a, design, 0.5 / ratio)

    curve = jp.critical_curve(end, at, (3, 1), 0.5 / 1.4, 0.32, 0.37, ds=0.05)
    folds = [e for e in curve.branch.events if e.name == "fold"]
    assert len(folds) == 1
    k = int(folds[0].index)
    tangent = curve.branch.tangents[:, -1]
    assert np.sign(tangent[k]) != np.sign(tangent[k + 1])
    p_fold = folds[0].parameter * 0.5 / 1.4
    assert p_fold <= min(curve.parameter[k], curve.parameter[k + 1]) + 1e-12
    assert p_fold < 0.5 / 1.4  # below the start: on the downward run
    # Both ends of the range are reached (the curve comes back up past the fold).
    np.testing.assert_allclose(curve.parameter[[0, -1]], [0.37, 0.37], rtol=1e-12)
