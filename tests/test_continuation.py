"""Pseudo-arclength continuation against closed-form branches."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp
from jaxplate._solution import result_name

pytestmark = pytest.mark.default_compilation


class Fold(jp.AbstractContinuationProblem):
    """`u^2 + p = 0`: the branch `p = -u^2`, one fold at `(0, 0)`."""

    def residual(self, u, p, args):
        return u**2 + p

    def stability(self, u, p):
        return None


class Pitchfork(jp.AbstractContinuationProblem):
    """`u' = p u - u^3`: trivial branch `u = 0` (unstable for `p > 0`) and the
    parabola `p = u^2`, crossing at the branch point `(0, 0)`."""

    def residual(self, u, p, args):
        return p * u - u**3

    def stability(self, u, p):
        return int(float(p - 3 * u[0] ** 2) > 0), 0


class Endpoint(jp.AbstractContinuationProblem):
    """`u = sqrt(1 - p)`: the branch ends at `(0, 1)`; nothing lies beyond it."""

    def residual(self, u, p, args):
        return u - jnp.sqrt(1 - p)

    def stability(self, u, p):
        return None


class NoRoot(jp.AbstractContinuationProblem):
    """`u^2 + p + 1 = 0`: no real root for `p > -1`."""

    def residual(self, u, p, args):
        return u**2 + p + 1

    def stability(self, u, p):
        return None


class Log(jp.AbstractContinuationProblem):
    """`log(u) + p = 0`: not finite for `u < 0`."""

    def residual(self, u, p, args):
        return jnp.log(u) + p

    def stability(self, u, p):
        return None


def _fold_branch(**kwargs):
    options = dict(ds=0.1, p_min=-1.0, p_max=1.0)
    options.update(kwargs)
    return jp.continuation(Fold(), jnp.array([-1.0]), -1.0, **options)


def test_fold_is_passed_and_located():
    branch = _fold_branch()
    assert result_name(branch.result) == "left_parameter_range"
    u, p = branch.states[:, 0], branch.parameter
    # On the closed-form branch, traversed once from u = -1 through the fold to u = 1.
    np.testing.assert_allclose(p, -(u**2), atol=1e-12)
    assert np.all(np.diff(u) > 0)
    assert u[0] == pytest.approx(-1.0, abs=1e-12) and u[-1] == pytest.approx(1.0, abs=1e-12)
    assert p[-1] == pytest.approx(-1.0, abs=1e-14)  # the last point lies on the bound
    # Tangents: (1, -2u) / sqrt(1 + 4u^2), oriented along the traversal.
    ref = np.stack([np.ones_like(u), -2 * u], axis=1) / np.sqrt(1 + 4 * u**2)[:, None]
    np.testing.assert_allclose(branch.tangents, ref, atol=1e-10)
    # One event, the fold, at p = 0.
    assert [e.name for e in branch.events] == ["fold"]
    fold = branch.events[0]
    assert abs(fold.parameter) < 1e-8
    assert abs(fold.state[0]) < 1e-6
    assert branch.parameter[fold.index] < 0 and branch.parameter[fold.index + 1] < 0
    assert u[fold.index] < 0 < u[fold.index + 1]
    assert branch.stable is None and branch.real_unstable is None
    json.dumps(branch.to_dict())


def test_pitchfork_branch_point_on_the_trivial_branch():
    branch = jp.continuation(Pitchfork(), jnp.array([0.0]), -1.0, ds=0.1, p_min=-1.0,
                             p_max=1.0)
    assert result_name(branch.result) == "left_parameter_range"
    np.testing.assert_array_equal(branch.states, 0.0)  # stays on u = 0 through p = 0
    assert branch.parameter[0] == -1.0 and branch.parameter[-1] == pytest.approx(1.0)
    names = sorted(e.name for e in branch.events)
    assert names == ["branch_point", "divergence"]
    bp = branch.events_named("branch_point")[0]
    assert abs(bp.parameter) < 1e-8
    # The linearisation p - 3u^2 goes through zero there: one real eigenvalue.
    div = branch.events_named("divergence")[0]
    assert abs(div.parameter) < 1e-8
    np.testing.assert_array_equal(branch.real_unstable, branch.parameter > 0)
    np.testing.assert_array_equal(branch.stable, branch.parameter <= 0)
    # Back down: the same point, now a restabilisation.
    down = jp.continuation(Pitchfork(), jnp.array([0.0]), 1.0, ds=0.1, p_min=-1.0,
                           p_max=1.0, direction=-1)
    assert sorted(e.name for e in down.events) == ["branch_point", "restabilisation"]
    assert all(abs(e.parameter) < 1e-8 for e in down.events)


class CountedPitchfork(Pitchfork):
    """The pitchfork whose `linearise` gives the unstable count with its Jacobian."""

    def linearise(self, x, args):
        u, p = x[:-1], x[-1]
        jac = jnp.concatenate([jnp.diag(p - 3 * u**2), u[:, None]], axis=1)
        return jac, jnp.stack([(p - 3 * u[0] ** 2 > 0).astype(int), jnp.array(0)])

    def stability(self, u, p):
        raise AssertionError("the counts come with the Jacobian")


def test_counts_from_the_linearisation_need_no_stability_call():
    # Points and the located divergence take the counts `linearise` computed.
    branch = jp.continuation(CountedPitchfork(), jnp.array([0.0]), -1.0, ds=0.1,
                             p_min=-1.0, p_max=1.0)
    assert result_name(branch.result) == "left_parameter_range"
    np.testing.assert_array_equal(branch.real_unstable, branch.parameter > 0)
    assert sorted(e.name for e in branch.events) == ["branch_point", "divergence"]
    assert all(abs(e.parameter) < 1e-8 for e in branch.events)


def test_pitchfork_tip_is_a_fold_and_a_branch_point():
    # Along the parabola p = u^2 from u = 1 down through the tip to u = -1.
    branch = jp.continuation(Pitchfork(), jnp.array([1.0]), 1.0, ds=0.1, p_min=-1.0,
                             p_max=1.0, direction=-1)
    u, p = branch.states[:, 0], branch.parameter
    np.testing.assert_allclose(p, u**2, atol=1e-12)
    assert u[-1] == pytest.approx(-1.0, abs=1e-12)
    assert sorted(e.name for e in branch.events) == ["branch_point", "fold"]
    for e in branch.events:
        assert abs(e.parameter) < 1e-8 and abs(e.state[0]) < 1e-4
    assert branch.stable.all()  # p - 3u^2 = -2u^2 <= 0: the parabola is stable


def test_step_control_recovers_from_rejected_steps():
    # Large steps across the sharply turning fold: the tangent turns too much and
    # the step is halved; with small steps nothing is rejected.
    turn = jp.PseudoArclength().max_turn
    coarse = _fold_branch(ds=0.2, ds_max=2.0)
    fine = _fold_branch(ds=0.02, ds_max=0.02)
    assert coarse.num_rejected > 0
    assert fine.num_rejected == 0
    assert coarse.num_points < fine.num_points
    for branch in (coarse, fine):
        assert result_name(branch.result) == "left_parameter_range"
        u, p = branch.states[:, 0], branch.parameter
        np.testing.assert_allclose(p, -(u**2), atol=1e-12)
        assert np.all(np.diff(u) > 0) and u[-1] == pytest.approx(1.0, abs=1e-12)
        # Consecutive tangents within the allowed turn.
        cos = np.sum(branch.tangents[1:] * branch.tangents[:-1], axis=1)
        assert np.all(cos >= np.cos(turn) - 1e-12)
        assert [e.name for e in branch.events] == ["fold"]
        assert abs(branch.events[0].parameter) < 1e-8


def test_max_points_reached():
    branch = _fold_branch(max_points=5)
    assert result_name(branch.result) == "max_steps_reached"
    assert branch.num_points == 5 and branch.states.shape == (5, 1)
    np.testing.assert_allclose(branch.parameter, -branch.states[:, 0] ** 2, atol=1e-12)


def test_step_size_too_small_at_the_end_of_a_branch():
    branch = jp.continuation(Endpoint(), jnp.array([1.0]), 0.0, ds=0.05, p_min=-1.0,
                             p_max=2.0)
    assert result_name(branch.result) == "step_size_too_small"
    assert branch.num_rejected > 0
    u, p = branch.states[:, 0], branch.parameter
    np.testing.assert_allclose(u, np.sqrt(1 - p), atol=1e-12)
    # It got to the end before giving up.
    assert 0 <= u[-1] < 1e-3 and 1 - 1e-6 < p[-1] <= 1


def test_failed_starts():
    branch = jp.continuation(NoRoot(), jnp.array([0.5]), 0.0, ds=0.1, p_min=-1.0, p_max=1.0)
    assert result_name(branch.result) == "singular_jacobian"
    assert branch.num_points == 0 and branch.events == ()
    branch = jp.continuation(Log(), jnp.array([-1.0]), 0.0, ds=0.1, p_min=-1.0, p_max=1.0)
    assert result_name(branch.result) == "nonfinite"
    assert branch.num_points == 0


def test_start_is_corrected_and_direction_is_followed():
    # A rough start is corrected at fixed p0; direction -1 runs towards p_min.
    branch = jp.continuation(Fold(), jnp.array([-0.9]), -0.25, ds=0.05, p_min=-1.0,
                             p_max=1.0, direction=-1)
    assert branch.states[0, 0] == pytest.approx(-0.5, abs=1e-12)
    assert np.all(np.diff(branch.parameter) < 0) and branch.parameter[-1] == -1.0
    assert branch.events == ()


def test_float32_smoke():
    branch = jp.continuation(
        Fold(), jnp.array([-1.0], jnp.float32), jnp.float32(-1.0), ds=0.1, p_min=-1.0,
        p_max=1.0, solver=jp.PseudoArclength(rtol=1e-5, atol=1e-6),
    )
    assert branch.states.dtype == np.float32
    assert result_name(branch.result) == "left_parameter_range"
    assert [e.name for e in branch.events] == ["fold"]
    assert abs(branch.events[0].parameter) < 1e-4


def test_bad_inputs():
    ok = dict(ds=0.1, p_min=-1.0, p_max=1.0)
    u0 = jnp.array([-1.0])
    with pytest.raises(ValueError, match="problem"):
        jp.continuation(lambda u, p, a: u, u0, -1.0, **ok)
    with pytest.raises(ValueError, match="u0"):
        jp.continuation(Fold(), jnp.zeros((1, 1)), -1.0, **ok)
    with pytest.raises(ValueError, match="`ds`"):
        jp.continuation(Fold(), u0, -1.0, **{**ok, "ds": -0.1})
    with pytest.raises(ValueError, match="ds_min"):
        jp.continuation(Fold(), u0, -1.0, **ok, ds_min=1.0)
    with pytest.raises(ValueError, match="p0"):
        jp.continuation(Fold(), u0, 2.0, **ok)
    with pytest.raises(ValueError, match="p_min"):
        jp.continuation(Fold(), u0, -1.0, **{**ok, "p_max": -2.0})
    with pytest.raises(ValueError, match="direction"):
        jp.continuation(Fold(), u0, -1.0, **ok, direction=0)
    with pytest.raises(ValueError, match="max_points"):
        jp.continuation(Fold(), u0, -1.0, **ok, max_points=1)
    with pytest.raises(ValueError, match="onset"):
        jp.continuation(Fold(), u0, -1.0, **ok, onset="fold")
    with pytest.raises(ValueError, match="max_turn"):
        jp.PseudoArclength(max_turn=2.0)
