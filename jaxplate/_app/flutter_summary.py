"""A flutter summary in the style of NASTRAN SOL145: per tracked mode, speed,
damping and frequency.

For an eigenvalue `s = sigma + i omega` of a tracked branch, `g = 2 sigma / omega`
(the structural-damping-like coefficient of the V-g method, positive when the
mode grows: the p-k method's `p = omega (gamma + i)`, `g = 2 gamma`, of the MSC
Nastran Aeroelastic Analysis User's Guide) and the ratio `zeta = -sigma / |s|`
(positive when it decays). `g` is undefined on a real (divergence) branch; `zeta`
is `-1` or `+1` there, and `0` at a root within the stability map's growth
threshold of zero (a divergence point: the sign of `sigma` is round-off there).
"""

import csv
import io
import math
import pathlib
from typing import TYPE_CHECKING

import numpy as np

from .._thresholds import GROWTH_TOL
from .folder import write_atomic

if TYPE_CHECKING:
    from .._analyses.tracking import TrackedBranches

COLUMNS = ("mode", "label", "speed_m_s", "damping_g", "damping_ratio_zeta", "frequency_hz")


def _ratio(num, den) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


def damping_g(eigenvalues) -> np.ndarray:
    """`g = 2 Re(s) / Im(s)` where `Im(s) > 0`, NaN elsewhere (real eigenvalues)."""
    s = np.asarray(eigenvalues)
    return _ratio(2.0 * s.real, np.abs(s.imag))


def damping_ratio(eigenvalues, zero: float = 0.0) -> np.ndarray:
    """`zeta = -Re(s) / |s|`: 0 where `0 < |s| <= zero` (1/s), NaN where `s = 0` or
    undefined."""
    s = np.asarray(eigenvalues)
    return np.where((np.abs(s) <= zero) & (np.abs(s) > 0), 0.0, _ratio(-s.real, np.abs(s)))


def tracked_arrays(tracked) -> dict:
    """`TrackedBranches` (or its `to_dict()`) as arrays: `speeds` `(S,)`;
    `frequency_hz`, `growth`, `eigenvalues` and `unstable` `(B, S)` (NaN where a
    branch does not exist); per branch `labels` and `parent`; `collisions`; `roots`,
    the branches that start at the first speed, by their frequency there."""
    if not isinstance(tracked, dict):
        tracked = tracked.to_dict()
    branches = tracked["branches"]

    def rows(key):
        return np.array([[math.nan if x is None else x for x in b[key]] for b in branches],
                        float).reshape(len(branches), len(tracked["speeds"]))

    frequency, growth = rows("frequency_hz"), rows("growth")
    with np.errstate(invalid="ignore"):
        unstable = growth > GROWTH_TOL * tracked["reference_frequency"]
    parent = np.array([b["parent"] for b in branches], int)
    roots = np.flatnonzero(parent < 0)
    roots = roots[np.argsort(np.nan_to_num(frequency[roots, 0]), kind="stable")].tolist()
    return {"speeds": np.asarray(tracked["speeds"], float), "frequency_hz": frequency,
            "growth": growth, "eigenvalues": growth + 2j * math.pi * frequency,
            "unstable": unstable, "labels": [b["name"] for b in branches],
            "parent": parent, "collisions": tracked["collisions"], "roots": roots,
            "reference_frequency": float(tracked["reference_frequency"])}


def summary_rows(tracked, points: int = 21) -> list[dict]:
    """One row per tracked mode (root branches by frequency at the first speed) and
    each of `points` speeds spread evenly over the grid."""
    t = tracked_arrays(tracked)
    v = t["speeds"]
    picks = np.unique([int(np.argmin(np.abs(v - x)))
                       for x in np.linspace(v[0], v[-1], min(points, v.size))])
    rows = []
    for mode, k in enumerate(t["roots"], start=1):
        s = t["eigenvalues"][k][picks]
        g = damping_g(s)
        zeta = damping_ratio(s, GROWTH_TOL * t["reference_frequency"])
        for i, j in enumerate(picks):
            if not np.isfinite(s[i]):
                continue
            rows.append({"mode": mode, "label": t["labels"][k],
                         "speed_m_s": float(v[j]), "damping_g": float(g[i]),
                         "damping_ratio_zeta": float(zeta[i]),
                         "frequency_hz": float(t["frequency_hz"][k][j])})
    return rows


def _signed(x: float) -> str:
    """`x` as `+0.12345`; round-off below the last digit as ` 0.00000`."""
    return " 0.00000" if abs(x) < 5e-6 else f"{x:+.5f}"


def summary_text(rows: list[dict]) -> str:
    """The rows as a SOL145-like text table, one block per mode."""
    lines = ["FLUTTER SUMMARY (tracked modes; g = 2 Re(s)/Im(s), > 0 grows; "
             "zeta = -Re(s)/|s|)"]
    for mode in sorted({r["mode"] for r in rows}):
        block = [r for r in rows if r["mode"] == mode]
        lines += ["", f"MODE {mode}  {block[0]['label']}",
                  f"  {'VELOCITY [m/s]':>15s} {'DAMPING g':>12s} {'ZETA':>10s} "
                  f"{'FREQUENCY [Hz]':>15s}"]
        for r in block:
            g = "n/a (real)" if not np.isfinite(r["damping_g"]) else _signed(r["damping_g"])
            lines.append(f"  {r['speed_m_s']:15.3f} {g:>12s} "
                         f"{_signed(r['damping_ratio_zeta']):>10s} {r['frequency_hz']:15.4f}")
    return "\n".join(lines)


def write_summary(tracked: "TrackedBranches | dict", out_dir,
                  points: int = 21) -> list[pathlib.Path]:
    """Write `flutter_summary.csv` and `flutter_summary.txt` to `out_dir`."""
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = summary_rows(tracked, points)
    csv_path, txt_path = out_dir / "flutter_summary.csv", out_dir / "flutter_summary.txt"
    table = io.StringIO(newline="")
    writer = csv.DictWriter(table, fieldnames=COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(csv_path, table.getvalue())
    write_atomic(txt_path, summary_text(rows) + "\n")
    return [csv_path, txt_path]
