"""Figures of tracked branches: V-f and V-g lines coloured per branch."""

import pathlib
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .._thresholds import ONSET_KINDS  # noqa: E402
from .flutter_summary import damping_g, tracked_arrays  # noqa: E402
from .plotting import frequency_limit, mark_transitions, save_figure  # noqa: E402

if TYPE_CHECKING:
    from .._analyses.tracking import TrackedBranches

_COLOURED = 10


def plot_tracked(tracked: "TrackedBranches | dict", out_dir, title: str = "",
                 all_modes: bool = False) -> list:
    """Write `vf_tracked.png` and `vg_tracked.png` (damping `g` against speed) for
    `TrackedBranches` (or its `to_dict()`); return their paths.

    One line per branch of `track_branches`. The `10` branches lowest in frequency
    at the first speed get a colour and a legend entry with their mode label; a
    branch born at a divergence (the decaying `-sigma`) takes its parent's colour,
    dashed; all others are thin grey. Where a branch grows (`Re > GROWTH_TOL
    omega_11`, as in `stability_map`) it is drawn thick with dots. Vertical lines
    mark the collisions, labelled with kind and speed: dashed black divergence,
    dashed green restabilisation, red flutter. Coloured branches carry their mode
    label at their right end. The V-f axis is zoomed to the modes that matter
    (the two lowest and every branch in a collision) unless `all_modes`.
    """
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = tracked_arrays(tracked)
    v, unstable, parent, frequency = t["speeds"], t["unstable"], t["parent"], t["frequency_hz"]
    num_branches = len(t["labels"])
    roots = [k for k in range(num_branches) if parent[k] < 0]
    start = [np.nan_to_num(frequency[k][np.isfinite(frequency[k])][0]) for k in roots]
    ranked = [roots[i] for i in np.argsort(start, kind="stable")]
    cmap = plt.get_cmap("tab10")
    colour = {k: cmap(i) for i, k in enumerate(ranked[:_COLOURED])}

    def style(k):
        root = k
        while parent[root] >= 0:
            root = parent[root]
        if root in colour:
            return colour[root], ("--" if root != k else "-"), 1.4
        return "0.6", "-", 0.8

    paths = []
    for key, data, ylabel in (
        ("vf", frequency, "frequency Im(s)/2pi [Hz]"),
        # Damping as in a V-g diagram (NASTRAN's g; undefined on real branches).
        ("vg", damping_g(t["eigenvalues"]), "damping g = 2 Re(s)/Im(s)"),
    ):
        fig, ax = plt.subplots(figsize=(7.5, 4.8), dpi=120)
        grey_done = False
        for k in [*ranked, *(k for k in range(num_branches) if k not in ranked)]:
            c, ls, lw = style(k)
            coloured = c != "0.6"
            if coloured:
                lab = t["labels"][k]
            else:
                lab = None if grey_done else "other branches"
                grey_done = True
            ax.plot(v, data[k], ls, color=c, lw=lw, label=lab, zorder=3 if coloured else 2)
            y_u = np.where(unstable[k], data[k], np.nan)
            if np.any(np.isfinite(y_u)):
                # Under the thin lines, so a partner at the same frequency shows.
                ax.plot(v, y_u, "-", color=c, lw=4, marker="o", ms=3, markevery=4,
                        alpha=0.7, zorder=2.5)
        mark_transitions(ax, [(0.5 * (c["v_from"] + c["v_to"]), c["kind"])
                              for c in t["collisions"]
                              if c["kind"] in ("divergence", "restabilisation", *ONSET_KINDS)])
        if key == "vf":
            if not all_modes:
                involved = [np.nanmax(np.abs(frequency[k]))
                            for c in t["collisions"] for k in c["branches"]
                            if np.any(np.isfinite(frequency[k]))]
                top = frequency_limit(frequency[:, 0], involved)
                if top is not None:
                    ax.set_ylim(0.0, top)
            lo, hi = ax.get_ylim()
            for k in ranked[:_COLOURED]:
                fin = np.flatnonzero(np.isfinite(data[k]))
                if fin.size and lo <= data[k][fin[-1]] <= hi:
                    ax.annotate(t["labels"][k], (v[fin[-1]], data[k][fin[-1]]),
                                xytext=(2, 0), textcoords="offset points", fontsize=6,
                                color=colour[k], va="center")
        ax.set_xlabel("flow speed V [m/s]")
        ax.set_ylabel(ylabel)
        ax.set_title((title + "  " if title else "") + "tracked branches (thick: growing)",
                     fontsize=10)
        ax.legend(fontsize=7, ncol=2, loc="best")
        paths.append(save_figure(fig, out_dir / f"{key}_tracked.png"))
    return paths
