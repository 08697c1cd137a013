"""Figures: frequency and growth rate against flow speed (V-f, V-g)."""

import math
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ._stability import GROWTH_TOL, StabilityMap  # noqa: E402


def plot_vf_vg(smap: StabilityMap, omega_ref: float, out_dir, title: str = "") -> list:
    """Write `vf.png` and `vg.png` for a stability map; return their paths.

    Each eigenvalue of the sweep is a dot (upper half-plane only for `f`), red
    where it grows; shaded bands are unstable intervals, dashed lines divergence,
    solid lines flutter onsets.
    """
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    v = np.repeat(smap.speeds[:, None], smap.eigenvalues.shape[1], axis=1)
    lam = smap.eigenvalues
    unstable = lam.real > GROWTH_TOL * omega_ref
    paths = []
    for key, ylabel in (("vf", "frequency Im(lambda)/2pi [Hz]"),
                        ("vg", "growth rate Re(lambda) [1/s]")):
        fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
        for iv in smap.intervals:
            if not iv.stable:
                ax.axvspan(iv.v_from, iv.v_to, color="0.9", zorder=0)
        if key == "vf":
            upper = lam.imag >= 0
            y = lam.imag / (2 * math.pi)
            mask_s, mask_u = upper & ~unstable, upper & unstable
        else:
            y = lam.real
            mask_s, mask_u = ~unstable, unstable
        ax.scatter(v[mask_s], y[mask_s], s=3, c="tab:blue", label="stable")
        ax.scatter(v[mask_u], y[mask_u], s=3, c="tab:red", label="growing")
        for t in smap.transitions:
            if t.kind == "divergence":
                ax.axvline(t.speed, color="k", ls="--", lw=0.8)
            elif t.kind == "flutter":
                ax.axvline(t.speed, color="tab:red", lw=0.8)
        ax.set_xlabel("flow speed V [m/s]")
        ax.set_ylabel(ylabel)
        ax.set_title(title + ("  (dashed: divergence, red: flutter onset)"))
        ax.legend(loc="upper left", markerscale=3)
        fig.tight_layout()
        path = out_dir / f"{key}.png"
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths
