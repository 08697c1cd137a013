"""Mode shapes of the critical points: the divergence shape, and the flutter shape
at four phases of its cycle."""

import pathlib

import numpy as np

from .plotting import plt, save_figure


def deflection(vector, modes, points: int = 61) -> np.ndarray:
    """`w(x, y) = sum_k v_k psi_k` on a `points x points` grid of the unit square
    (complex for a complex modal vector), rows along `y`; `modes` is the mode set's
    `(nx, ny)` (a checked pair, as `basis.mode_shape` gives: this module runs in
    the figure process, without JAX)."""
    nx, ny = (int(m) for m in modes)
    t = np.linspace(0.0, 1.0, points)
    sx = np.sin(np.pi * np.outer(t, np.arange(1, nx + 1)))
    sy = np.sin(np.pi * np.outer(t, np.arange(1, ny + 1)))
    v = np.asarray(vector).reshape(nx, ny)
    return sy @ v.T @ sx.T  # (y, x)


def plot_mode_shapes(points: list[dict], modes, a: float, b: float, out_dir,
                     title: str = "") -> list[pathlib.Path]:
    """Write `mode_shapes.png`: one row per critical point (`jobs.critical`'s dicts
    with `mode_shape`), the real shape of a divergence, and for an oscillatory
    onset the deflection `Re(w e^(i phi))` at `phi = 0, 45, 90, 135` degrees (the
    flow runs along `x`: a travelling wave moves downstream); `modes` is the
    mode set's `(nx, ny)`. **Returns:** the paths written (none without points)."""
    rows = [p for p in points if p.get("converged") and "mode_shape" in p]
    if not rows:
        return []
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ncol = 4
    fig = plt.figure(figsize=(2.4 * ncol, 2.3 * len(rows) + 0.4), dpi=110)
    grid = fig.add_gridspec(len(rows), ncol)
    extent = (0.0, a, 0.0, b)
    for r, p in enumerate(rows):
        vec = np.array([complex(re, im) for re, im in p["mode_shape"]])
        w = deflection(vec, modes)
        oscillatory = p["frequency_hz"] > 0
        phases = (0, 45, 90, 135) if oscillatory else (0,)
        scale = np.max(np.abs(w))
        for c in range(len(phases)):  # no axes in the empty cells (half the drawing)
            ax = fig.add_subplot(grid[r, c])
            field = np.real(w * np.exp(1j * np.deg2rad(phases[c]))) / scale
            ax.imshow(field, origin="lower", extent=extent, cmap="RdBu_r", vmin=-1, vmax=1,
                      aspect="equal")
            ax.contour(np.linspace(0, a, field.shape[1]), np.linspace(0, b, field.shape[0]),
                       field, levels=[0.0], colors="k", linewidths=0.6)
            head = (f"{p['transition'].replace('_', ' ')}\n{p['speed']:.5g} m/s"
                    + (f", {p['frequency_hz']:.4g} Hz" if oscillatory else ""))
            ax.set_title(head + (f"\nphase {phases[c]} deg" if oscillatory else ""),
                         fontsize=7)
            ax.set_xticks([0, a])
            ax.set_yticks([0, b])
            ax.tick_params(labelsize=6)
            if c == 0:
                ax.set_ylabel("y [m]", fontsize=7)
            if r == len(rows) - 1:
                ax.set_xlabel("x [m] (flow ->)", fontsize=7)
    fig.suptitle((title + "  " if title else "") + "critical mode shapes (w / max|w|)",
                 fontsize=9)
    return [save_figure(fig, out_dir / "mode_shapes.png")]
