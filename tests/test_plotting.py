"""Figures: the transitions are labelled, the V-f axes zoom to the modes that matter,
time histories show a readable window, and the commands report progress."""

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from jaxplate._app.cli import main  # noqa: E402
from jaxplate._app.plotting import (  # noqa: E402
    dominant_period,
    frequency_limit,
    mark_transitions,
    plot_simulation,
)


def test_transitions_are_marked_and_labelled_with_their_speeds():
    fig, ax = plt.subplots()
    ax.plot([0, 800], [0, 1])
    mark_transitions(ax, [(555.02, "restabilisation"), (401.29, "divergence"),
                          (599.51, "coupled_mode_flutter"), (700.0, "real_to_complex")])
    texts = sorted(t.get_text() for t in ax.texts)
    plt.close(fig)
    # Every onset named with its speed; a change of type that is not a transition
    # of stability (real_to_complex) is not drawn.
    assert texts == ["coupled mode flutter\n599.51 m/s", "divergence\n401.29 m/s",
                     "restabilisation\n555.02 m/s"]
    assert len(ax.lines) == 1 + 3


def test_frequency_zoom_keeps_the_two_lowest_modes_and_every_mode_in_a_transition():
    f0 = np.array([-679.0, 233.0, -233.0, 679.0, 679.0, 1155.0, 1540.0, -1155.0])
    assert frequency_limit(f0) == pytest.approx(1.25 * 679.0)      # conjugates counted once
    assert frequency_limit(f0, [1300.0]) == pytest.approx(1.25 * 1300.0)
    assert frequency_limit(f0, [np.nan, 100.0]) == pytest.approx(1.25 * 679.0)
    assert frequency_limit(np.array([np.nan, 0.0])) is None


def test_dominant_period_of_a_sine_and_of_a_short_record():
    t = np.linspace(0.0, 1.0, 4001)
    period = 1.0 / 37.0
    assert dominant_period(t, 0.3 + np.sin(2 * math.pi * t / period)) == pytest.approx(
        period, rel=1e-5)
    assert dominant_period(t[:50], np.sin(2 * math.pi * t[:50] / period)) is None


class _Sim:
    """A stand-in `Simulation`: two modes of a (2, 1) set oscillating at 50 Hz."""

    def __init__(self, duration):
        self.ts = np.linspace(0.0, duration, 4001)
        w = 2 * math.pi * 50.0
        self.theta = np.stack([1e-3 * np.sin(w * self.ts), 1e-4 * np.cos(w * self.ts)], 1)
        self.theta_dot = np.gradient(self.theta, self.ts, axis=0)
        self.speed = 10.0


@pytest.mark.parametrize("duration, panels", [(1.0, 2), (0.2, 1)])
def test_long_time_histories_get_a_window_of_a_few_periods(tmp_path, monkeypatch, duration,
                                                          panels):
    import jaxplate._app.plotting as plotting

    axes_per_figure = []
    original = plotting.save_figure

    def save(fig, path):
        axes_per_figure.append(len(fig.axes))
        return original(fig, path)

    monkeypatch.setattr(plotting, "save_figure", save)
    paths = plot_simulation(_Sim(duration), tmp_path, modes=(2, 1), window_periods=8)
    assert [p.name for p in paths] == ["time_history.png", "phase.png"]
    assert all(p.stat().st_size > 0 for p in paths)
    # 50 periods in 1 s: the whole record and its last 8 periods; 10 in 0.2 s: one.
    assert axes_per_figure == [panels, 1]


def test_stability_reports_progress_on_stderr_and_quiet_silences_it(capsys, tmp_path):
    argv = ["stability", "--modes", "2", "--fluid-modes", "4", "--samples", "21"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "stability sweep over 21 speeds" in err and err.startswith("[")
    assert main([*argv, "--quiet"]) == 0
    assert capsys.readouterr().err == ""
