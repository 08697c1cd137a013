"""Analyses of a scene. Each asks the workspace for the models it needs, no more."""

import math

import numpy as np

from ._scene import Workspace
from ._stability import StabilityMap, stability_map

TWO_PI = 2.0 * math.pi


def _hz(omega) -> list[float]:
    return [float(w) / TWO_PI for w in np.asarray(omega)]


def linear_stability(
    ws: Workspace, v_min: float = 0.0, v_max: float | None = None, num: int = 201
) -> tuple[dict, StabilityMap]:
    """Frequencies, divergence speeds, flutter onset and the stability map.

    **Returns:** `(results, smap)`: a JSON-ready dict and the `StabilityMap`.
    """
    model = ws.linear_model
    smap = stability_map(model, v_max, v_min=v_min, num=num)
    vdiv = [float(v) for v in np.asarray(model.divergence_speeds()) if np.isfinite(v)]
    flutter = smap.flutter_speed
    flutter_frequency = None
    for t in smap.transitions:
        if t.kind == "flutter":
            flutter_frequency = t.frequency / TWO_PI
            break
    fluid = ws.fluid

    def labels(v):
        if v is None:
            return None
        out = {"speed": v, "lambda": float(model.dynamic_pressure_parameter(v))}
        if fluid is not None:
            out["mach"] = v / float(fluid.sound_speed)
        return out

    results = {
        "frequencies_dry_hz": _hz(model.dry_frequencies()),
        "frequencies_wet_hz": _hz(model.natural_frequencies()),
        "divergence_speeds": vdiv,
        "flutter_speed": flutter,
        "flutter_frequency_hz": flutter_frequency,
        "first_divergence": labels(vdiv[0] if vdiv else None),
        "first_flutter": labels(flutter),
        "mass_ratio": float(model.mass_ratio()),
        "speed_range": [float(smap.speeds[0]), float(smap.speeds[-1])],
        **smap.to_dict(),
        "units": {
            "speeds": "m/s",
            "frequencies": "Hz",
            "lambda": "rho_w V^2 a^3 / D",
            "mass_ratio": "rho_w a / (rho_p h)",
            "mach": "V / sound_speed (label only; the fluid is incompressible)",
        },
    }
    return results, smap
