"""Scenes: a plate, its fluid, mode counts and the analyses to run on them.

A scene is plain data (it round-trips through JSON). Running it builds a
`Workspace` whose models are built lazily, on first use by an analysis, so a
linear scene never builds cubic terms and an in-vacuo scene never builds the fluid
kernel.
"""

import dataclasses
import functools
import json
import pathlib
from typing import Any

from .._models.linear import LinearModel, linear_model
from .._models.reduced import ReducedModel, reduced_model
from .._physics.fluid.potential import PotentialFlow
from .._physics.plate import Plate
from .._physics.vonkarman import VonKarmanTerms, vonkarman_terms
from .._validation import check_count, check_mode_count, check_nonnegative

PLATE_KEYS = ("a", "b", "h", "E", "nu", "rho")
NONLINEAR_KEYS = ("edges", "curvature", "method")
KNOWN_ANALYSES = ("linear", "critical", "equilibria")


@dataclasses.dataclass(frozen=True)
class Scene:
    """What to compute, in SI units.

    **Fields:**

    - `name`: used for the results folder.
    - `plate`: dict of `Plate` arguments (`a, b, h, E, nu, rho`); missing keys take
      the seed's defaults.
    - `fluid`: dict of `PotentialFlow` arguments (`rho`, `circulation_modes`,
      `sound_speed`), or
      None for vacuum.
    - `modes`: `Ns`, plate modes per direction.
    - `nonlinear`: dict of `vonkarman_terms` options (`edges`, `curvature`,
      `method`), used only by nonlinear analyses.
    - `damping_ratio`: modal structural damping ratio of the dry modes (0: none).
    - `speed_range`: `[v_min, v_max]` in m/s; `v_max` None picks twice the first
      divergence speed.
    - `samples`: speeds in the eigenvalue sweep.
    - `analyses`: names of the analyses to run, from `KNOWN_ANALYSES`:
      `"linear"` (frequencies, stability map), `"critical"` (Newton-refined
      critical points and their elasticities; needs `"linear"`), `"equilibria"`
      (buckled states; builds the von Karman terms).
    """

    name: str = "seed-water"
    plate: dict = dataclasses.field(default_factory=dict)
    fluid: dict | None = dataclasses.field(default_factory=lambda: {"circulation_modes": 16})
    modes: int = 4
    nonlinear: dict = dataclasses.field(default_factory=dict)
    damping_ratio: float = 0.0
    speed_range: tuple = (0.0, None)
    samples: int = 201
    analyses: tuple = ("linear", "critical", "equilibria")

    def __post_init__(self):
        unknown = set(self.plate) - set(PLATE_KEYS)
        if unknown:
            raise ValueError(
                f"scene `plate` has unknown keys {sorted(unknown)}; use {list(PLATE_KEYS)}."
            )
        if self.fluid is not None:
            unknown = set(self.fluid) - {"rho", "circulation_modes", "sound_speed"}
            if unknown:
                raise ValueError(
                    f"scene `fluid` has unknown keys {sorted(unknown)}; use rho, "
                    "circulation_modes, sound_speed (or null for vacuum)."
                )
        unknown = set(self.nonlinear) - set(NONLINEAR_KEYS)
        if unknown:
            raise ValueError(
                f"scene `nonlinear` has unknown keys {sorted(unknown)}; use "
                f"{list(NONLINEAR_KEYS)}."
            )
        check_mode_count("modes", self.modes)
        check_nonnegative("damping_ratio", self.damping_ratio)
        check_count("samples", self.samples, "speeds in the sweep")
        if len(self.speed_range) != 2:
            raise ValueError("scene `speed_range` must be [v_min, v_max] (v_max may be null).")
        bad = [a for a in self.analyses if a not in KNOWN_ANALYSES]
        if bad:
            raise ValueError(
                f"scene `analyses` has unknown names {bad}; choose from {list(KNOWN_ANALYSES)}."
            )
        if "critical" in self.analyses and "linear" not in self.analyses:
            raise ValueError(
                "scene `analyses`: \"critical\" refines the stability map's transitions; "
                "add \"linear\" too."
            )
        # Build the physical objects once to validate their values.
        self.build_plate()
        self.build_fluid()

    def build_plate(self) -> Plate:
        return Plate(**self.plate)

    def build_fluid(self) -> PotentialFlow | None:
        return None if self.fluid is None else PotentialFlow(**self.fluid)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["speed_range"] = list(self.speed_range)
        d["analyses"] = list(self.analyses)
        if "curvature" in d["nonlinear"]:
            d["nonlinear"]["curvature"] = list(d["nonlinear"]["curvature"])
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Scene":
        d = dict(d)
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"scene has unknown keys {sorted(unknown)}.")
        if "speed_range" in d:
            d["speed_range"] = tuple(d["speed_range"])
        if "analyses" in d:
            d["analyses"] = tuple(d["analyses"])
        return cls(**d)

    @classmethod
    def from_json(cls, path) -> "Scene":
        path = pathlib.Path(path)
        if not path.exists():
            raise ValueError(f"scene file {str(path)!r} does not exist.")
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"scene file {str(path)!r} is not valid JSON: {e}") from None
        return cls.from_dict(data)

    def inputs(self) -> dict[str, Any]:
        """The physical inputs actually used (defaults filled in), for results files."""
        plate = self.build_plate()
        fluid = self.build_fluid()
        out = {
            "plate": {k: float(getattr(plate, k)) for k in PLATE_KEYS},
            "plate_modes": self.modes,
            "damping_ratio": self.damping_ratio,
            "fluid": None,
        }
        if "equilibria" in self.analyses:
            out["nonlinear"] = {
                "edges": self.nonlinear.get("edges", "movable"),
                "curvature": list(self.nonlinear.get("curvature", (0.0, 0.0))),
            }
        if fluid is not None:
            out["fluid"] = {
                "model": "two-sided incompressible potential flow",
                "rho": float(fluid.rho),
                "circulation_modes": fluid.circulation_modes,
                "sound_speed": float(fluid.sound_speed),
            }
        return out


class Workspace:
    """Lazily built models of a scene: each is built on first use, then reused."""

    def __init__(self, scene: Scene):
        self.scene = scene

    @functools.cached_property
    def plate(self) -> Plate:
        return self.scene.build_plate()

    @functools.cached_property
    def fluid(self) -> PotentialFlow | None:
        return self.scene.build_fluid()

    @functools.cached_property
    def linear_model(self) -> LinearModel:
        zeta = self.scene.damping_ratio
        return linear_model(
            self.plate, self.fluid, self.scene.modes, damping_ratios=zeta or None
        )

    @functools.cached_property
    def nonlinear_terms(self) -> VonKarmanTerms:
        return vonkarman_terms(self.plate, self.scene.modes, **self.scene.nonlinear)

    @functools.cached_property
    def reduced_model(self) -> ReducedModel:
        return reduced_model(self.linear_model, self.nonlinear_terms)

    @functools.cached_property
    def linear_rom(self) -> ReducedModel:
        """The reduced model without von Karman terms (never builds them)."""
        return reduced_model(self.linear_model, None)


DEFAULT_SCENE = Scene()
