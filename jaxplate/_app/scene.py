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

import numpy as np

from .._models.design import Design, build, nonlinear_terms
from .._models.linear import LinearModel
from .._models.reduced import ReducedModel, reduced_model
from .._physics.basis import mode_shape
from .._physics.circulation.edge import EdgeBasis
from .._physics.circulation.sine import SineBasis
from .._physics.fluid.base import AbstractFluid
from .._physics.fluid.piston import PistonTheory
from .._physics.fluid.potential import PotentialFlow
from .._physics.laminate import LaminatedPlate, PlyMaterial
from .._physics.plate import AbstractPlate, Plate
from .._physics.vonkarman import VonKarmanTerms
from .._validation import check_count, check_nonnegative

PLATE_KEYS = tuple(f.name for f in dataclasses.fields(Plate))
#: A laminated plate: `{"a", "b", "laminate": {"angles", "thicknesses", "material"}}`.
LAMINATE_KEYS = ("angles", "thicknesses", "material")
MATERIAL_KEYS = tuple(f.name for f in dataclasses.fields(PlyMaterial))
#: The keys a scene's `plate` may hold in any of its three forms.
PLATE_FORMS_KEYS = PLATE_KEYS + ("laminate", "thickness_coefficients")
NONLINEAR_KEYS = ("edges", "curvature", "method")
KNOWN_ANALYSES = ("linear", "critical", "equilibria", "bifurcation")
#: Fluid models a scene may name (`"model"`, default "potential") and their keys.
FLUID_MODELS = {
    "potential": (PotentialFlow, ("rho", "circulation_modes", "sound_speed",
                                  "circulation_basis")),
    "piston": (PistonTheory, ("mach", "rho", "aerodynamic_damping", "one_sided")),
}


@dataclasses.dataclass(frozen=True)
class Scene:
    """What to compute, in SI units.

    **Fields:**

    - `name`: used for the results folder.
    - `plate`: dict of `Plate` arguments (`a, b, h, E, nu, rho`); missing keys take
      the seed's defaults. Two other forms: a laminate, `{"a": .., "b": ..,
      "laminate": {"angles": [deg, ...], "thicknesses": [m, ...], "material":
      {"E1": .., "E2": .., "G12": .., "nu12": .., "rho": ..}}}` (a
      `LaminatedPlate`, plies bottom to top, material keys default to T300/5208,
      each a number or one per ply), and a variable thickness, the `Plate` keys
      plus `"thickness_coefficients": [[c_00, c_01, ..], [c_10, ..], ..]` (a
      `VariableThicknessPlate` on that uniform plate).
    - `fluid`: dict of fluid-model arguments, or None for vacuum. `"model"` names
      the model: `"potential"` (default; `PotentialFlow`: `rho`,
      `circulation_modes`, `sound_speed`, and `circulation_basis`: `"sine"`, the
      seed's and the default, or `"edge"`, the edge-singular `EdgeBasis`) or
      `"piston"` (`PistonTheory`: `mach`,
      `rho`, `aerodynamic_damping`, `one_sided`).
    - `modes`: `Ns`, plate modes per direction (`Ns x Ns`), or `[nx, ny]`
      (streamwise x spanwise), e.g. `[8, 1]` for panel flutter.
    - `nonlinear`: dict of von Karman options (`edges`, `curvature`, `method`);
      `edges` and `curvature` belong to the design, `method` to `build`.
    - `damping_ratio`: modal structural damping ratio of the dry modes (0: none).
    - `inplane_loads`: `[Nx, Ny]` in N/m (tension positive), or None for none.
    - `speed_range`: `[v_min, v_max]` in m/s; `v_max` None picks twice the first
      divergence speed (1000 m/s without divergence).
    - `samples`: speeds in the eigenvalue sweep.
    - `analyses`: names of the analyses to run, from `KNOWN_ANALYSES`:
      `"linear"` (frequencies, stability map), `"critical"` (Newton-refined
      critical points and their elasticities; needs `"linear"`), `"equilibria"`
      (buckled states; builds the von Karman terms), `"bifurcation"` (the
      bifurcation diagram, `jaxplate.bifurcation_diagram`: Hopf points, nonlinear
      modes, limit cycles, rhombs, buckled states, backbone; a piston-theory scene
      must give `speed_range`'s top).

    `design` is the `jaxplate.Design` of the physical fields.

    **Raises:** `ValueError` for unknown keys (listing the known ones) or invalid
    values, naming the field.
    """

    name: str = "seed-water"
    plate: dict = dataclasses.field(default_factory=dict)
    fluid: dict | None = dataclasses.field(default_factory=lambda: {"circulation_modes": 16})
    modes: int | tuple = 4
    nonlinear: dict = dataclasses.field(default_factory=dict)
    damping_ratio: float = 0.0
    inplane_loads: tuple | None = None
    speed_range: tuple = (0.0, None)
    samples: int = 201
    analyses: tuple = ("linear", "critical", "equilibria")

    def __post_init__(self):
        _plate_form(self.plate)
        if self.fluid is not None:
            _fluid_model(self.fluid)
        _check_keys("nonlinear", self.nonlinear, NONLINEAR_KEYS)
        if isinstance(self.modes, list):  # JSON gives a list for a pair
            object.__setattr__(self, "modes", tuple(self.modes))
        mode_shape(self.modes, "modes")
        if self.damping_ratio is not None:
            check_nonnegative("damping_ratio", self.damping_ratio)
        if self.inplane_loads is not None and len(self.inplane_loads) != 2:
            raise ValueError(
                "scene `inplane_loads` must be [Nx, Ny] in N/m (or null for none), got "
                f"{list(self.inplane_loads)}."
            )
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
        # Build the design once to validate the physical values.
        self.design

    @functools.cached_property
    def design(self) -> Design:
        """The `jaxplate.Design` of this scene (plate, fluid, damping, loads, edges,
        curvature)."""
        zeta = self.damping_ratio
        return Design(
            plate=_build_plate(self.plate),
            fluid=None if self.fluid is None else _build_fluid(self.fluid),
            damping_ratio=None if not zeta else zeta,
            inplane_loads=None if self.inplane_loads is None else tuple(self.inplane_loads),
            edges=self.nonlinear.get("edges", "movable"),
            curvature=self.nonlinear.get("curvature"),
        )

    def build_plate(self) -> AbstractPlate:
        return self.design.plate

    def build_fluid(self) -> AbstractFluid | None:
        return self.design.fluid

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d = json.loads(json.dumps(d))  # deep copy; tuples become lists
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Scene":
        d = dict(d)
        known = [f.name for f in dataclasses.fields(cls)]
        unknown = set(d) - set(known)
        if unknown:
            raise ValueError(f"scene has unknown keys {sorted(unknown)}; use {known}.")
        for key in ("speed_range", "analyses", "inplane_loads"):
            if d.get(key) is not None:
                d[key] = tuple(d[key])
        return cls(**d)

    @classmethod
    def from_json(cls, path) -> "Scene":
        return cls.from_dict(read_json(path))

    def inputs(self) -> dict[str, Any]:
        """The physical inputs actually used (defaults filled in), for results files."""
        design = self.design
        plate, fluid = design.plate, design.fluid
        out = {
            "plate": _plate_inputs(plate),
            "plate_modes": self.modes if isinstance(self.modes, int) else list(self.modes),
            "damping_ratio": self.damping_ratio,
            "fluid": None,
        }
        if design.inplane_loads is not None:
            out["inplane_loads"] = [float(x) for x in design.inplane_loads]
        if "equilibria" in self.analyses or design.curvature is not None:
            curvature = (0.0, 0.0) if design.curvature is None else design.curvature
            out["nonlinear"] = {
                "edges": design.edges,
                "curvature": [float(k) for k in curvature],
            }
        if isinstance(fluid, PotentialFlow):
            out["fluid"] = {
                "model": "two-sided incompressible potential flow",
                "rho": float(fluid.rho),
                "circulation_modes": fluid.circulation_modes,
                "circulation_basis": "edge" if isinstance(fluid.basis, EdgeBasis) else "sine",
                "sound_speed": float(fluid.sound_speed),
            }
        elif isinstance(fluid, PistonTheory):
            out["fluid"] = {
                "model": "first-order supersonic piston theory",
                "mach": float(fluid.mach),
                "rho": float(fluid.rho),
                "aerodynamic_damping": fluid.aerodynamic_damping,
                "one_sided": fluid.one_sided,
            }
        return out


def _check_keys(field: str, d: dict, known) -> None:
    if not isinstance(d, dict):
        raise ValueError(f"scene `{field}` must be a JSON object (dict), got {d!r}.")
    unknown = set(d) - set(known)
    if unknown:
        raise ValueError(f"scene `{field}` has unknown keys {sorted(unknown)}; use {list(known)}.")


def _plate_form(d: dict) -> str:
    """`"isotropic"`, `"laminate"` or `"variable_thickness"`: the form of a scene's
    `plate` dict, its keys checked."""
    _check_keys("plate", d, PLATE_FORMS_KEYS)
    if "laminate" in d:
        _check_keys("plate", d, ("a", "b", "laminate"))
        lam = d["laminate"]
        _check_keys("plate.laminate", lam, LAMINATE_KEYS)
        missing = [k for k in ("angles", "thicknesses") if k not in lam]
        if missing:
            raise ValueError(
                f"scene `plate.laminate` needs {missing}: one fibre angle (degrees) and "
                "one thickness (m) per ply, bottom to top."
            )
        _check_keys("plate.laminate.material", lam.get("material", {}), MATERIAL_KEYS)
        return "laminate"
    if "thickness_coefficients" in d:
        return "variable_thickness"
    return "isotropic"


def _build_plate(d: dict) -> AbstractPlate:
    """The plate of a scene's `plate` dict (`Scene`, field `plate`)."""
    form = _plate_form(d)
    if form == "laminate":
        lam = d["laminate"]
        geometry = {k: d[k] for k in ("a", "b") if k in d}
        return LaminatedPlate(**geometry, angles=lam["angles"], thicknesses=lam["thicknesses"],
                              material=PlyMaterial(**lam.get("material", {})))
    if form == "variable_thickness":
        # Imported here: the variable-thickness plate is an optional module.
        from .._physics.thickness import VariableThicknessPlate

        uniform = Plate(**{k: v for k, v in d.items() if k != "thickness_coefficients"})
        try:
            return VariableThicknessPlate(plate=uniform,
                                          coefficients=d["thickness_coefficients"])
        except ValueError as e:
            # The plate names its own field; a scene author knows the scene's key.
            raise ValueError(
                "scene plate `thickness_coefficients`: "
                + str(e).replace("`coefficients`", "`thickness_coefficients`")
            ) from None
    return Plate(**d)


def _listed(x):
    """A float, or a (nested) list of floats for an array."""
    arr = np.asarray(x, dtype=float)
    return float(arr) if arr.ndim == 0 else arr.tolist()


def _plate_inputs(plate: AbstractPlate) -> dict:
    """The physical inputs of `plate` in the scene's `plate` form (defaults filled in)."""
    if isinstance(plate, LaminatedPlate):
        return {
            "a": float(plate.a),
            "b": float(plate.b),
            "laminate": {
                "angles": _listed(plate.angles),
                "thicknesses": _listed(plate.thicknesses),
                "material": {k: _listed(getattr(plate.material, k)) for k in MATERIAL_KEYS},
            },
        }
    if isinstance(plate, Plate):
        return {k: float(getattr(plate, k)) for k in PLATE_KEYS}
    inner = getattr(plate, "plate", None)
    if isinstance(inner, Plate) and hasattr(plate, "coefficients"):
        out = {k: float(getattr(inner, k)) for k in PLATE_KEYS}
        out["thickness_coefficients"] = _listed(plate.coefficients)
        return out
    return {k: _listed(v) for k, v in plate.parameters().items()}


def _fluid_model(d: dict):
    """The fluid class a scene's `fluid` dict names, its keys checked."""
    if not isinstance(d, dict):
        raise ValueError(
            f"scene `fluid` must be a JSON object (dict) or null for vacuum, got {d!r}."
        )
    name = d.get("model", "potential")
    if name not in FLUID_MODELS:
        raise ValueError(
            f"scene `fluid` has unknown model {name!r}; use one of {list(FLUID_MODELS)}."
        )
    cls, keys = FLUID_MODELS[name]
    _check_keys("fluid", d, ("model",) + keys)
    if name == "piston" and "mach" not in d:
        raise ValueError('scene `fluid` of model "piston" needs `mach` (> 1).')
    return cls


CIRCULATION_BASES = {"sine": SineBasis, "edge": EdgeBasis}


def _build_fluid(d: dict) -> AbstractFluid:
    kwargs = {k: v for k, v in d.items() if k not in ("model", "circulation_basis")}
    if "circulation_basis" in d:
        name = d["circulation_basis"]
        if name not in CIRCULATION_BASES:
            raise ValueError(f"scene `fluid` has unknown circulation_basis {name!r}; use "
                             f"one of {list(CIRCULATION_BASES)}.")
        kwargs["basis"] = CIRCULATION_BASES[name]()
    return _fluid_model(d)(**kwargs)


class Workspace:
    """Lazily built models of a scene's design: each is built (`build`) on first use,
    then reused."""

    def __init__(self, scene: Scene):
        self.scene = scene

    @property
    def design(self) -> Design:
        return self.scene.design

    @property
    def plate(self) -> AbstractPlate:
        return self.design.plate

    @property
    def fluid(self) -> AbstractFluid | None:
        return self.design.fluid

    @functools.cached_property
    def linear_model(self) -> LinearModel:
        return build(self.design, self.scene.modes)

    @functools.cached_property
    def reduced_model(self) -> ReducedModel:
        # On the linear model already built (not a second assembly by `build`).
        method = self.scene.nonlinear.get("method", "auto")
        terms = nonlinear_terms(self.design, self.scene.modes, method=method)
        return reduced_model(self.linear_model, terms)

    @property
    def nonlinear_terms(self) -> VonKarmanTerms:
        return self.reduced_model.nonlinear

    @functools.cached_property
    def linear_rom(self) -> ReducedModel:
        """The reduced model without von Karman terms (never builds them)."""
        return reduced_model(self.linear_model, None)


def default_scene() -> Scene:
    """The seed plate in water (`jaxplate run` with no scene file).

    Built on call, not at import: a `Scene` builds its `Design` at once, in the
    dtype in force then, and `import jaxplate` comes before the command line turns
    float64 on (a module-level scene held a float32 plate: `h = 0.01999999955`,
    divergence speed off by 2e-8)."""
    return Scene()


def read_json(path) -> dict:
    """The JSON object of a scene file. **Raises:** `ValueError` naming the file when
    it does not exist or is not valid JSON."""
    path = pathlib.Path(path)
    if not path.exists():
        raise ValueError(f"scene file {str(path)!r} does not exist.")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"scene file {str(path)!r} is not valid JSON: {e}") from None


def split_block(path, key: str, known: tuple, example: str) -> tuple[dict, dict]:
    """`(scene_dict, block)`: a scene file's extra top-level block `key` (a study
    such as `"sweep"` or `"optimize"`, read by its command) and the rest, the scene.

    **Raises:** `ValueError` naming the file or the key for a missing file, invalid
    JSON, no such block (the message shows `example`), a block that is not an
    object, or unknown keys in it (listing `known`).
    """
    data = read_json(path)
    if not isinstance(data, dict) or key not in data:
        raise ValueError(f'scene file {str(path)!r} has no "{key}" block: add e.g. '
                         f'"{key}": {example}.')
    block = data.pop(key)
    if not isinstance(block, dict):
        raise ValueError(f'scene "{key}" must be a JSON object, got {block!r}.')
    unknown = set(block) - set(known)
    if unknown:
        raise ValueError(f'scene "{key}" has unknown keys {sorted(unknown)}; use '
                         f"{list(known)}.")
    return data, block
