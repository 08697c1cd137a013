"""Mode shapes of the critical points: the divergence shape, and the flutter shape
at four phases of its cycle."""

import pathlib

import matplotlib
import numpy as np

from .plotting import heading, plt, save_figure


def deflection(vector, modes, points: int = 61) -> np.ndarray:
    """`w(x, y) = sum_k v_k psi_k` on a `points x points` grid of the unit square, rows
    along `y`, for the mode set's `(nx, ny)` (no JAX: the figure process runs it)."""
    nx, ny = (int(m) for m in modes)
    t = np.linspace(0.0, 1.0, points)
    sx = np.sin(np.pi * np.outer(t, np.arange(1, nx + 1)))
    sy = np.sin(np.pi * np.outer(t, np.arange(1, ny + 1)))
    v = np.asarray(vector).reshape(nx, ny)
    return sy @ v.T @ sx.T  # (y, x)


def plot_mode_shapes(points: list[dict], modes, a: float, b: float, out_dir,
                     title: str = "") -> list[pathlib.Path]:
    """Write `mode_shapes.png` of the critical points' `mode_shape`s, `w / max|w|`:
    divergences four to a row, then a row per onset, `Re(w e^(i phi))` at `phi = 0,
    45, 90, 135` degrees; returns the paths written (none without points)."""
    shown = [p for p in points if p.get("converged") and "mode_shape" in p]
    if not shown:
        return []
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ncol = 4
    static = [p for p in shown if not p["frequency_hz"] > 0]
    moving = [p for p in shown if p["frequency_hz"] > 0]
    panels = [(i // ncol, i % ncol, p, None) for i, p in enumerate(static)]
    first = -(-len(static) // ncol)  # rows of static shapes
    panels += [(first + k, c, p, phase) for k, p in enumerate(moving)
               for c, phase in enumerate((0, 45, 90, 135))]
    nrows = first + len(moving)
    below = {(r - 1, c) for r, c, _, _ in panels}  # panels with another under them
    width, height = 2.4 * ncol, 2.3 * nrows + 0.6
    fig = plt.figure(figsize=(width, height), dpi=110)
    # Fixed margins and gaps (inches) for the ticks, labels and three-line titles:
    # what `tight_layout` finds, without drawing the figure twice.
    left, right, bottom, top, gap_x, gap_y = 0.5, 0.95, 0.42, 0.75, 0.42, 0.62
    cell_w = (width - left - right - (ncol - 1) * gap_x) / ncol
    cell_h = (height - bottom - top - (nrows - 1) * gap_y) / nrows
    grid = fig.add_gridspec(nrows, ncol, left=left / width, right=1 - right / width,
                            bottom=bottom / height, top=1 - top / height,
                            wspace=gap_x / cell_w, hspace=gap_y / cell_h)
    extent = (0.0, a, 0.0, b)
    fields = {}
    for r, c, p, phase in panels:
        if id(p) not in fields:
            vec = np.array([complex(re, im) for re, im in p["mode_shape"]])
            w = deflection(vec, modes)
            fields[id(p)] = w / np.max(np.abs(w))
        w = fields[id(p)]
        field = np.real(w if phase is None else w * np.exp(1j * np.deg2rad(phase)))
        ax = fig.add_subplot(grid[r, c])
        ax.imshow(field, origin="lower", extent=extent, cmap="RdBu_r", vmin=-1, vmax=1,
                  aspect="equal", interpolation="bilinear")  # a smooth field
        ax.contour(np.linspace(0, a, field.shape[1]), np.linspace(0, b, field.shape[0]),
                   field, levels=[0.0], colors="k", linewidths=0.6)
        head = (f"{p['transition'].replace('_', ' ')}\n{p['speed']:.5g} m/s"
                + ("" if phase is None else f", {p['frequency_hz']:.4g} Hz"))
        ax.set_title(head + ("" if phase is None else f"\nphase {phase} deg"), fontsize=7)
        ax.set_xticks([0, a])
        ax.set_yticks([0, b])
        ax.tick_params(labelsize=6)
        if c == 0:
            ax.set_ylabel("y [m]", fontsize=7)
        if (r, c) not in below:
            ax.set_xlabel("x [m] (flow ->)", fontsize=7)
    # One colour scale for every panel, in the right margin.
    cax = fig.add_axes([1 - (right - 0.25) / width, bottom / height, 0.12 / width,
                        1 - (bottom + top) / height])
    fig.colorbar(matplotlib.cm.ScalarMappable(matplotlib.colors.Normalize(-1, 1), "RdBu_r"),
                 cax=cax, label="w / max|w|")
    cax.tick_params(labelsize=6)
    cax.yaxis.label.set_fontsize(7)
    fig.suptitle(heading(title, "critical mode shapes (w / max|w|)"),
                 fontsize=9, y=1 - 0.12 / height, va="top")
    return [save_figure(fig, out_dir / "mode_shapes.png", laid_out=True)]
