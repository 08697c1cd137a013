"""Figures of a bifurcation diagram: the seed's Fig. 2, and a backbone."""

import pathlib

import numpy as np

from .plotting import heading, mark_transitions, new_axes, plt, save_figure, segments

_ORDER_COLOURS = ("tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink")


def plot_bifurcation(diagram, out_dir, title: str = "") -> list[pathlib.Path]:
    """Write `bifurcation.png` (max deflection / h against `lambda` or speed: the flat
    state, critical points, nonlinear-mode curves within the tolerance, limit cycles,
    rhombs, buckled states) and the diagram's `backbone.png`; return the paths."""
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    h = diagram.length
    lam_axis = diagram.parameter == "lambda"
    to_x = diagram.lambda_of_speed if lam_axis else (lambda v: v)
    fig, ax = new_axes((8, 5))
    drawn_flat = set()
    for iv in diagram.stability.intervals:
        style = "-" if iv.stable else ":"
        lab = "flat state, " + ("stable" if iv.stable else "unstable")
        ax.plot([to_x(iv.v_from), to_x(iv.v_to)], [0, 0], style, color="k", lw=1.6,
                label=None if lab in drawn_flat else lab)
        drawn_flat.add(lab)
    top = 0.0
    cycles = diagram.limit_cycles
    if cycles:
        x = np.array([to_x(c.speed) for c in cycles])
        y = np.array([float(c.max_deflection) for c in cycles]) / h
        top = max(top, float(np.max(y)))
        segments(ax, x, y, [bool(c.stable) for c in cycles], "tab:blue",
                 "limit cycle (exact), {}", marker="o", ms=3.5, lw=1.8)
        for e in diagram.cycle_events:
            xe = to_x(e["speed"])
            ye = np.interp(xe, x, y)
            ax.plot([xe], [ye], "X", color="tab:red", ms=8)
            ax.annotate(e["kind"].replace("_", " "), (xe, ye), textcoords="offset points",
                        xytext=(6, -12), fontsize=8, color="tab:red")
    tol = f"{100 * diagram.tolerance:.3g} %"
    for name, curves, style in (("nonlinear mode", diagram.nonlinear_mode, "-"),
                                ("seed's mode", diagram.seed_mode, "-.")):
        for (order, curve), colour in zip(sorted(curves.items()), _ORDER_COLOURS):
            if not lam_axis:
                continue
            xs, ys = np.asarray(curve["lambda"]), np.asarray(curve["max_deflection"]) / h
            ok = np.isfinite(ys)
            ax.plot(xs, ys, style, color=colour, lw=1.0,
                    label=f"{name}, order {order} (error estimate < {tol})")
            if np.any(ok) and not ok[-1]:  # where the estimate reaches the tolerance
                i = int(np.flatnonzero(ok)[-1])
                ax.plot([xs[i]], [ys[i]], "|", color=colour, ms=12, mew=2)
                ax.annotate(f"{order}", (xs[i], ys[i]), textcoords="offset points",
                            xytext=(4, 2), fontsize=7, color=colour)
    rh = diagram.direct_integration
    if rh:
        ax.plot([r["lambda"] if lam_axis else r["speed"] for r in rh],
                [r["settled_max_deflection_m"] / h for r in rh], "D", color="k", ms=6,
                mfc="none", label="direct integration from the mode (settled)")
    for br, colour in zip(diagram.equilibria, ("tab:green", "tab:olive")):
        path = br.path()
        amp = br.sign * path["max_deflection"] / h
        top = max(top, float(np.nanmax(np.abs(amp))) if amp.size else 0.0)
        segments(ax, path["speeds"], amp, path["stable"], colour,
                 f"buckled state ({'+-'[br.sign < 0]}), {{}}")
    ax.set_xlabel("dynamic pressure parameter lambda" if lam_axis else "flow speed V [m/s]")
    ax.set_ylabel("max |w| / h" + (" (signed for buckled states)" if diagram.equilibria
                                   else ""))
    ax.set_title(heading(title, "bifurcation diagram"))
    ax.axhline(0, color="0.85", lw=0.5, zorder=0)
    if top > 0:
        ax.set_ylim(-0.1 * top if not diagram.equilibria else -1.15 * top, 1.15 * top)
    # Critical points: a dot on the flat state, and a line labelled above the data;
    # a Hopf point's label carries its verdict.
    verdicts = {round(float(hp["lambda_cr"] if lam_axis else hp["speed"]), 6):
                "supercritical" if hp["supercritical"] else "subcritical"
                for hp in diagram.hopf_points}
    marks = []
    for p in diagram.critical:
        xp = float(p["lambda"] if lam_axis else p["speed"])
        ax.plot([xp], [0], "o", color="tab:red", ms=5, zorder=5)
        name = p["transition"].replace("_", " ")
        verdict = verdicts.pop(round(xp, 6), None)
        marks.append((xp, p["transition"], f"{name} ({verdict})" if verdict else name))
    marks += [(x, "hopf", f"hopf ({verdict})") for x, verdict in verdicts.items()]
    if marks:  # the abscissa from just before the first critical point
        first = min(x for x, _, _ in marks)
        right = ax.get_xlim()[1]
        ax.set_xlim(max(0.0, first - 0.1 * (right - first)), right)
    mark_transitions(ax, marks, "lambda = {:.5g}" if lam_axis else "{:.5g} m/s")
    ax.legend(fontsize=7, loc="lower right", title_fontsize=7,  # under a rising branch
              title=None if cycles or diagram.hopf_points else
              "no limit cycle on this range (see the summary)")
    paths = [save_figure(fig, out_dir / "bifurcation.png")]
    bb = diagram.backbone
    if bb is not None:
        fig, ax = plt.subplots(figsize=(6, 4.2), dpi=120)
        ok = np.isfinite(bb.frequencies)
        ax.plot(bb.frequencies[ok] / (2 * np.pi), bb.amplitudes[ok] / h, "o-", color="tab:blue")
        ax.set(xlabel="frequency [Hz]", ylabel="master-mode amplitude / h",
               title=f"backbone at V = {bb.speed:.4g} m/s (undamped periodic family)")
        paths.append(save_figure(fig, out_dir / "backbone.png"))
    return paths
