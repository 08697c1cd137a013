"""The example scenes the README quotes are valid, and declare what it says."""

import pathlib

from jaxplate._app.optimize_cmd import read_optimize_scene
from jaxplate._app.sweep_cmd import read_sweep_scene
from jaxplate._physics.thickness import VariableThicknessPlate

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


def test_sweep_example_is_the_readme_thickness_by_length_grid():
    scene, block = read_sweep_scene(EXAMPLES / "sweep_thickness_length.json")
    assert block["quantity"] == "divergence" and block["gradient"] is True
    assert list(block["parameters"]) == ["plate.h", "plate.a"]
    assert [v.size for v in block["parameters"].values()] == [21, 21]
    assert scene.modes == 4


def test_optimize_example_is_the_readme_thickness_study():
    scene, block = read_optimize_scene(EXAMPLES / "optimize_thickness.json")
    assert block["study"] == "max_critical_speed"
    assert set(block["variables"]) == {"plate.coefficients[2, 0]", "plate.coefficients[4, 0]"}
    assert isinstance(scene.design.plate, VariableThicknessPlate)
    assert scene.design.plate.coefficients.shape == (5, 1)
