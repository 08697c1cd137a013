"""Mode-shape figures of critical points: the deflection field against a direct sum."""

import numpy as np

from jaxplate._app.plotting_shapes import deflection, plot_mode_shapes


def test_deflection_is_the_modal_sum_and_the_figure_is_written(tmp_path, figures):
    rng = np.random.default_rng(1)
    v = rng.standard_normal(6) + 1j * rng.standard_normal(6)  # (nx, ny) = (3, 2)
    w = deflection(v, (3, 2), points=21)
    t = np.linspace(0.0, 1.0, 21)
    x, y = t[7], t[13]
    direct = sum(v[(i - 1) * 2 + (j - 1)] * np.sin(i * np.pi * x) * np.sin(j * np.pi * y)
                 for i in (1, 2, 3) for j in (1, 2))
    np.testing.assert_allclose(w[13, 7], direct, rtol=1e-13)
    assert np.abs(w[0]).max() < 1e-15 and np.abs(w[:, -1]).max() < 1e-14  # edges
    points = [
        {"transition": "divergence", "kind": "divergence", "speed": 400.0,
         "frequency_hz": 0.0, "converged": True, "mode_shape": [[1.0, 0.0]] + [[0.0, 0.0]] * 5},
        {"transition": "coupled_mode_flutter", "kind": "coupled_mode_flutter", "speed": 600.0,
         "frequency_hz": 246.0, "converged": True,
         "mode_shape": [[z.real, z.imag] for z in v]},
        {"transition": "hopf", "kind": "hopf", "speed": 1.0, "frequency_hz": 1.0,
         "converged": False, "mode_shape": [[0.0, 0.0]] * 6},
    ]
    (path,) = plot_mode_shapes(points, (3, 2), 0.6, 0.4, tmp_path, title="seed")
    assert path.name == "mode_shapes.png" and path.stat().st_size > 10_000
    # One colour bar for the panels' common scale, inside the figure; one title.
    (fig,) = figures
    fig.canvas.draw()
    bars = [ax for ax in fig.axes if ax.get_ylabel() == "w / max|w|"]
    assert len(bars) == 1 and len(fig.axes) == 1 + 4 + 1
    assert fig.bbox.contains(*bars[0].get_tightbbox().p1)
    assert fig._suptitle.get_text() == "seed: critical mode shapes (w / max|w|)"
    assert plot_mode_shapes(points[2:], (3, 2), 0.6, 0.4, tmp_path) == []
