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
    # The data, a line per drawn transition and the rule under the labels' band.
    assert len(ax.lines) == 1 + 3 + 1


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


# Checks that a figure reads: no text over another text, the legend or the data.


def _data_points(ax):
    """Display coordinates of what an axes draws: line vertices with their segments
    sampled every 2 pixels, and scatter points; clipped parts left out."""
    out = []
    for artist in [*ax.lines, *ax.collections]:
        if not artist.get_visible():
            continue
        if isinstance(artist, matplotlib.lines.Line2D):
            xy = artist.get_transform().transform(artist.get_xydata())
            seg = [np.linspace(p, q, 2 + int(np.hypot(*(q - p)) / 2))
                   for p, q in zip(xy[:-1], xy[1:])
                   if np.all(np.isfinite(p)) and np.all(np.isfinite(q))]
            xy = np.concatenate([xy, *seg]) if seg else xy
        elif hasattr(artist, "get_offsets") and len(artist.get_offsets()):
            xy = artist.get_offset_transform().transform(artist.get_offsets())
        else:
            continue
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        clip = artist.get_clip_box() if artist.get_clip_on() else None
        if clip is not None:
            xy = xy[(xy[:, 0] >= clip.x0) & (xy[:, 0] <= clip.x1) & (xy[:, 1] >= clip.y0)
                    & (xy[:, 1] <= clip.y1)]
        out.append(xy)
    return np.concatenate(out) if out else np.zeros((0, 2))


def overlaps(fig) -> list:
    """What covers what: `(text, other)` for every text of the figure's axes that
    overlaps another text, the legend or the drawn data."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    found = []
    for ax in fig.axes:
        texts = [t for t in [*ax.texts, ax.title] if t.get_visible() and t.get_text()]
        boxes = [t.get_window_extent(r) for t in texts]
        for i in range(len(texts)):
            for j in range(i + 1, len(texts)):
                if boxes[i].overlaps(boxes[j]):
                    found.append((texts[i].get_text(), texts[j].get_text()))
        legend = ax.get_legend()
        if legend is not None:
            box = legend.get_window_extent(r)
            found += [(t.get_text(), "legend") for t, b in zip(texts, boxes) if b.overlaps(box)]
        xy = _data_points(ax)
        for t, b in zip(texts, boxes):
            inside = ((xy[:, 0] > b.x0) & (xy[:, 0] < b.x1) & (xy[:, 1] > b.y0)
                      & (xy[:, 1] < b.y1))
            if t is not ax.title and inside.any():
                found.append((t.get_text(), "data"))
    return found


def _texts(fig) -> list[str]:
    return [t.get_text() for ax in fig.axes for t in [*ax.texts, ax.title]] + [
        fig._suptitle.get_text() if fig._suptitle is not None else ""]


def _readable(fig):
    """Titles without double spaces, and nothing overlaps."""
    for ax in fig.axes:
        assert "  " not in ax.get_title(), ax.get_title()
    assert "  " not in (fig._suptitle.get_text() if fig._suptitle is not None else "")
    assert overlaps(fig) == []


@pytest.fixture(scope="module")
def seed3():
    import jaxplate as jp
    from jaxplate._analyses.tracking import track_branches

    model = jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes=8), 3)
    smap = jp.stability_map(model, 800.0, num=161)
    tracked = track_branches(model, smap.speeds)
    newton = [(float(t.speed), t.kind) for t in smap.transitions]
    return model, smap, tracked, newton


def test_vf_vg_labels_stand_clear_of_the_data_and_of_each_other(seed3, figures, tmp_path):
    from jaxplate._app.plotting import plot_vf_vg

    model, smap, _, _ = seed3
    plot_vf_vg(smap, float(model.reference_frequency), tmp_path, "seed")
    assert len(figures) == 2
    for fig in figures:
        _readable(fig)
        (ax,) = fig.axes
        assert "[m/s]" in ax.get_xlabel() and ax.get_ylabel().endswith(("[Hz]", "[1/s]"))
        marks = [t.get_text() for t in ax.texts]
        assert len(marks) == 3 and all(m.endswith(" m/s") for m in marks)


def test_tracked_figures_label_the_newton_speeds_clear_of_the_data(seed3, figures, tmp_path):
    from jaxplate._app.plotting_tracked import plot_tracked

    _, smap, tracked, newton = seed3
    plot_tracked(tracked, tmp_path, "seed", marks=newton)
    for fig in figures:
        _readable(fig)
        # The collisions are located to a refined grid step; the labels are the
        # precise speeds given (Newton's, or the stability map's).
        for speed, kind in newton:
            assert f"{kind.replace('_', ' ')}\n{speed:.5g} m/s" in _texts(fig)
    # The coalesced pair ends at one point: both end labels show, apart.
    ends = [t for t in figures[0].axes[0].texts if t.get_text() in ("(1,1)", "(2,1)")]
    assert len(ends) == 2


def _legend_matches_the_drawing(ax):
    """Every legend entry names an artist that draws something, and every labelled
    artist that draws something is in the legend."""
    drawn = set()
    for line in ax.lines:
        y = np.asarray(line.get_ydata(), float)
        if not line.get_label().startswith("_") and np.isfinite(y).any():
            drawn.add(line.get_label())
    drawn |= {p.get_label() for p in [*ax.patches, *ax.collections]
              if not p.get_label().startswith("_")}
    assert {t.get_text() for t in ax.get_legend().get_texts()} == drawn


def test_equilibria_legend_lists_what_is_drawn(figures, tmp_path):
    from jaxplate._app.plotting import plot_equilibria

    speeds = [400.0, 450.0, 500.0, 550.0]

    def branch(sign, stable):
        return {"sign": sign, "events": [],
                "path": {"speeds": speeds, "max_deflection": [0.0, 0.01, 0.02, 0.03],
                         "stable": stable}}

    smap = {"stability_map": [
        {"v_from": 0.0, "v_to": 400.0, "real_unstable": 0, "complex_unstable": 0},
        {"v_from": 400.0, "v_to": 550.0, "real_unstable": 1, "complex_unstable": 0}]}
    plot_equilibria([branch(1, [True] * 4), branch(-1, [True, True, False, False])], smap,
                    0.02, tmp_path, "seed")
    (fig,) = figures
    _readable(fig)
    (ax,) = fig.axes
    _legend_matches_the_drawing(ax)
    names = {t.get_text() for t in ax.get_legend().get_texts()}
    assert "buckled (+) unstable" not in names and "buckled (-) unstable" in names
    assert {"flat state, stable", "flat state, unstable"} <= names


def _diagram(piston: bool):
    """A stand-in `BifurcationDiagram`: the water seed's (divergence, buckled states,
    restabilisation, flutter) or the piston plate's (a Hopf point, its cycles, the
    nonlinear mode and a rhomb near the Hopf point)."""
    from types import SimpleNamespace as NS

    h = 0.02
    if piston:
        lam = np.linspace(510.62, 800.0, 15)
        amp = 2.2 * np.sqrt((lam - 510.0) / 290.0) * h
        return NS(
            length=h, parameter="lambda", lambda_of_speed=lambda v: 2.0 * v,
            stability=NS(intervals=[NS(v_from=0.0, v_to=255.31, stable=True),
                                    NS(v_from=255.31, v_to=450.0, stable=False)]),
            limit_cycles=[NS(speed=x / 2, max_deflection=a, stable=True)
                          for x, a in zip(lam, amp)],
            cycle_events=[], backbone=None, equilibria=[],
            # order 3 cut (NaN) where its error estimate passed the tolerance
            nonlinear_mode={3: {"lambda": lam.tolist(), "max_deflection": np.where(
                lam < 700.0, 1.2 * amp, np.nan).tolist()}},
            seed_mode={}, tolerance=0.01,
            direct_integration=[{"lambda": 520.0, "speed": 260.0,
                                 "settled_max_deflection_m": 0.12 * h}],
            critical=[{"transition": "hopf", "speed": 255.31, "lambda": 510.62}],
            hopf_points=[{"lambda_cr": 510.62, "speed": 255.31, "supercritical": True}])
    v = np.linspace(405.99, 811.0, 30)
    amp = 3.0 * np.sqrt((v - 405.99) / 405.0) * h

    class Branch:
        def __init__(self, sign):
            self.sign = sign

        def path(self):
            return {"speeds": v, "max_deflection": amp, "stable": np.ones(v.size, bool)}

    return NS(
        length=h, parameter="speed", lambda_of_speed=None,
        stability=NS(intervals=[NS(v_from=0.0, v_to=405.99, stable=True),
                                NS(v_from=405.99, v_to=561.73, stable=False),
                                NS(v_from=561.73, v_to=613.99, stable=True),
                                NS(v_from=613.99, v_to=811.0, stable=False)]),
        limit_cycles=[], cycle_events=[], backbone=None, nonlinear_mode={}, seed_mode={},
        tolerance=0.01,
        direct_integration=[], equilibria=[Branch(1), Branch(-1)], hopf_points=[],
        critical=[{"transition": t, "speed": s, "lambda": 1.0} for t, s in (
            ("divergence", 405.99), ("restabilisation", 561.73),
            ("coupled_mode_flutter", 613.99))])


@pytest.mark.parametrize("piston", [False, True])
def test_bifurcation_labels_stand_clear_of_the_branches(piston, figures, tmp_path):
    from jaxplate._app.plotting_bifurcation import plot_bifurcation

    plot_bifurcation(_diagram(piston), tmp_path, title="water")
    (fig,) = figures
    _readable(fig)
    marks = [t.get_text() for t in fig.axes[0].texts if "\n" in t.get_text()]
    if piston:
        assert marks == ["hopf (supercritical)\nlambda = 510.62"]
        # the order-3 curve ends with a bar at its last valid sample
        (bar,) = [ln for ln in fig.axes[0].lines if ln.get_marker() == "|"]
        assert bar.get_xdata()[0] == max(x for x in np.linspace(510.62, 800.0, 15) if x < 700)
    else:  # speeds with their unit
        assert marks == ["divergence\n405.99 m/s", "restabilisation\n561.73 m/s",
                         "coupled mode flutter\n613.99 m/s"]


def test_sweep_figure_has_units_and_an_arrow_scale(figures, tmp_path):
    from jaxplate._app.sweep_cmd import _plot

    h, a = np.linspace(0.01, 0.03, 5), np.linspace(0.4, 0.8, 4)
    values = 400.0 * (h[:, None] / 0.02) ** 1.5 * (0.5 / a[None, :])
    grads = np.stack([1.5 * values / h[:, None], -values / a[None, :]], axis=-1)
    _plot(tmp_path / "sweep.png", {"plate.h": h, "plate.a": a}, values, grads, "divergence")
    (fig,) = figures
    _readable(fig)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "plate.h [m]" and ax.get_ylabel() == "plate.a [m]"
    assert fig.axes[1].get_ylabel() == "divergence speed [m/s]"
    # The arrows' scale: a key arrow, labelled with the speed change it stands for.
    (key,) = [c for c in ax.get_children() if isinstance(c, matplotlib.quiver.QuiverKey)]
    assert key.text.get_text().endswith("m/s per axis range")
    assert not key.text.get_window_extent().overlaps(ax.title.get_window_extent())


def _design_result():
    from types import SimpleNamespace as NS

    return NS(initial_params={"plate.coefficients[2, 0]": 0.0, "plate.h": 0.02},
              params={"plate.coefficients[2, 0]": 0.35, "plate.h": 0.024})


def test_design_figure_shows_zero_bars_and_its_whole_y_label(figures, tmp_path):
    from jaxplate._app.optimize_cmd import _plot_design

    _plot_design(tmp_path / "design.png", _design_result())
    (fig,) = figures
    _readable(fig)
    (ax,) = fig.axes
    fig.canvas.draw()
    label = ax.yaxis.label.get_window_extent()
    assert fig.bbox.x0 <= label.x0 and label.y0 >= fig.bbox.y0 and label.y1 <= fig.bbox.y1
    # Every value is drawn as a marker, a zero "before" one too (a bar of height 0
    # is invisible), at its bar.
    marked = {(round(float(x), 6), round(float(y), 6)) for line in ax.lines
              if line.get_marker() not in ("None", None, "")
              for x, y in zip(line.get_xdata(), line.get_ydata())}
    assert {(-0.2, 0.0), (0.8, 1.0), (0.2, 0.35), (1.2, 1.2)} <= marked
    ticks = [t.get_text() for t in ax.get_xticklabels()]
    assert ticks == ["plate.coefficients[2, 0]\n0 -> 0.35", "plate.h [m]\n0.02 -> 0.024"]


def test_optimize_growth_figure_is_titled_by_what_it_plots(figures, tmp_path):
    from types import SimpleNamespace as NS

    from jaxplate._app.optimize_cmd import _plot_vg

    v = np.linspace(0.0, 700.0, 8)
    lam = np.stack([0.01 * v + 100j, -0.01 * v + 100j], axis=1)
    smap = NS(eigenvalues=lam, speeds=v, transitions=[NS(speed=420.0, kind="divergence")])
    _plot_vg(tmp_path / "vg.png", smap, smap)
    (fig,) = figures
    _readable(fig)
    (ax,) = fig.axes
    assert ax.get_ylabel() == "growth rate Re(s) [1/s]"
    assert "V-g" not in ax.get_title() and "growth rate" in ax.get_title()
