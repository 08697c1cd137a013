"""Convergence of the seed plate's linear picture in the mode counts Ns and N1.

Writes convergence_linear.{json,md} (to a scratch folder; with `--record` to
benchmarks/results/): first wet frequency, first
divergence speed, restabilisation speed and coupled-mode flutter onset for each
(Ns, N1), with the wall time of each model build + stability map.

Run: python benchmarks/convergence_linear.py
"""

import json
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _output import output_dir  # noqa: E402
from tqdm import tqdm  # noqa: E402

import jaxplate as jp  # noqa: E402

NS = (2, 3, 4, 5, 6)
N1 = (4, 8, 12, 16, 24, 32)


def main():
    out = output_dir()
    plate = jp.Plate()
    rows = []
    for ns in NS:
        for n1 in tqdm(N1, desc=f"Ns={ns}"):
            if n1 < ns:
                continue
            t0 = time.perf_counter()
            model = jp.linear_model(plate, jp.PotentialFlow(circulation_modes=n1), ns)
            smap = jp.stability_map(model, 900.0, num=181)
            elapsed = time.perf_counter() - t0
            vd = np.asarray(model.divergence_speeds())
            restab = [t.speed for t in smap.transitions if t.kind == "restabilisation"]
            rows.append({
                "Ns": ns, "N1": n1,
                "f_wet1_hz": float(model.natural_frequencies()[0]) / (2 * np.pi),
                "v_div1": float(vd[0]),
                "v_restab": restab[0] if restab else None,
                "v_flutter": smap.flutter_speed,
                "seconds": elapsed,
            })
    (out / "convergence_linear.json").write_text(json.dumps(rows, indent=2))
    lines = [
        "# Seed plate in water: convergence in Ns (plate) and N1 (circulation)",
        "",
        "Steel 0.5 x 0.5 x 0.02 m, water both sides. Speeds in m/s. `seconds`: model",
        "build + stability map on [0, 900] m/s (181 samples), first-call compile included.",
        "",
        "| Ns | N1 | f_wet1 [Hz] | V_div1 | V_restab | V_flutter | seconds |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        fmt = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
        lines.append(
            f"| {r['Ns']} | {r['N1']} | {r['f_wet1_hz']:.3f} | {r['v_div1']:.3f} | "
            f"{fmt(r['v_restab'])} | {fmt(r['v_flutter'])} | {r['seconds']:.2f} |"
        )
    (out / "convergence_linear.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
