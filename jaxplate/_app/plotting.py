"""Figures: frequency and growth rate against flow speed (V-f, V-g)."""

import math
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .._analyses.stability import GROWTH_TOL, StabilityMap  # noqa: E402
from .._solution import ONSET_KINDS  # noqa: E402


def save_figure(fig, path: pathlib.Path) -> pathlib.Path:
    """Lay out, write and close `fig`; return `path`."""
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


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
            elif t.kind in ONSET_KINDS:
                ax.axvline(t.speed, color="tab:red", lw=0.8)
        ax.set_xlabel("flow speed V [m/s]")
        ax.set_ylabel(ylabel)
        ax.set_title(title + ("  (dashed: divergence, red: flutter onset)"))
        ax.legend(loc="upper left", markerscale=3)
        paths.append(save_figure(fig, out_dir / f"{key}.png"))
    return paths


def plot_equilibria(branches, smap: StabilityMap | None, thickness: float, out_dir,
                    title: str = "") -> pathlib.Path:
    """Write `equilibria.png`: largest deflection / h of the static states vs speed.

    Each branch is drawn along its continuation points (every one a converged
    corrector; folds followed, marked x), solid where a state is stable, dashed
    where not; samples without a state are never drawn. The flat state (w = 0) is
    drawn along the axis, solid where the stability map says stable.
    """
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    for br, color in zip(branches, ("tab:blue", "tab:orange")):
        path = br.path()
        amp = br.sign * path["max_deflection"] / thickness
        stable = np.asarray(path["stable"], bool)
        # Dashed segments reach into their stable neighbours: no gaps at a change.
        unstable = ~stable
        unstable[1:] |= ~stable[:-1]
        unstable[:-1] |= ~stable[1:]
        name = f"buckled ({'+-'[br.sign < 0]})"
        for mask, ls, lab in ((stable, "-", "stable"), (unstable, "--", "unstable")):
            ax.plot(path["speeds"], np.where(mask, amp, np.nan), ls, color=color,
                    label=f"{name} {lab}")
        folds = [e for e in br.event_list() if e["kind"] == "fold"]
        if folds:
            ax.plot([e["speed"] for e in folds],
                    [br.sign * e["max_deflection"] / thickness for e in folds],
                    "x", color=color, label=f"{name} folds")
    if smap is not None:
        for iv in smap.intervals:
            ax.plot([iv.v_from, iv.v_to], [0, 0], "-" if iv.stable else ":", color="k", lw=1.5)
    ax.set_xlabel("flow speed V [m/s]")
    ax.set_ylabel("signed max |w| / h")
    ax.set_title(title + "  static states (flat: black, dotted where unstable)")
    ax.legend(fontsize=8)
    return save_figure(fig, out_dir / "equilibria.png")


def plot_simulation(sim, out_dir, modes_to_show: int = 3, title: str = "") -> list:
    """Write `time_history.png` and `phase.png` for a `Simulation`."""
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ts = np.asarray(sim.ts)
    theta = np.asarray(sim.theta)
    theta_dot = np.asarray(sim.theta_dot)
    order = np.argsort(-np.abs(theta).max(axis=0))[:modes_to_show]
    ns = int(round(np.sqrt(theta.shape[1])))
    label = lambda k: f"theta_({k // ns + 1},{k % ns + 1})"  # noqa: E731
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    for k in order:
        ax.plot(ts * 1e3, theta[:, k] * 1e3, lw=0.8, label=label(k))
    ax.set_xlabel("t [ms]")
    ax.set_ylabel("modal amplitude [mm]")
    ax.set_title(f"{title} V = {float(sim.speed):.4g} m/s")
    ax.legend(fontsize=8)
    p1 = save_figure(fig, out_dir / "time_history.png")
    fig, ax = plt.subplots(figsize=(5, 5), dpi=120)
    k = order[0]
    ax.plot(theta[:, k] * 1e3, theta_dot[:, k], lw=0.6)
    ax.set_xlabel(f"{label(k)} [mm]")
    ax.set_ylabel(f"d/dt {label(k)} [m/s]")
    ax.set_title("phase portrait")
    p2 = save_figure(fig, out_dir / "phase.png")
    return [p1, p2]
