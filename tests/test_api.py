import subprocess
import sys

import jaxplate as jp

PUBLIC = """PeriodicOrbit periodic_orbit Backbone backbone LimitCycle limit_cycle
HopfNormalForm HopfVerdict first_lyapunov_coefficient hopf_verdict NonlinearMode nonlinear_mode
CriticalPoint CriticalCurve critical_curve critical_points solve_critical_point
EquilibriumBranch
equilibrium_branch AbstractFluid FluidMatrices PistonTheory PotentialFlow
hypersingular_matrix LinearModel linear_model Plate ReducedModel reduced_model Scene
critical_speed_function elasticities Design build Simulation simulate
StabilityInterval StabilityMap Transition eigenvalue_sweep stability_map
geometric_stiffness rayleigh_damping structural_damping structural_mass
structural_stiffness TrackedBranches track_branches VonKarmanTerms vonkarman_force
vonkarman_terms
continuation Branch BranchEvent AbstractContinuationProblem PseudoArclength
EquilibriumProblem
AbstractPlate LaminatedPlate PlyMaterial VariableThicknessPlate
sweep design_grid SweepResult
optimize OptimizationResult Evaluation critical_candidates critical_speeds CriticalSpeeds
ks_aggregate maximize_critical_speed minimize_mass minimize_cycle_amplitude parametrize
plate_mass LostCandidate mach_study""".split()


def test_public_names_are_exported():
    # The README's API sketch uses these names.
    missing = [name for name in PUBLIC if not hasattr(jp, name)]
    assert missing == []
    assert jp.__version__ != "0.0.0"


def test_import_jaxplate_loads_nothing_until_a_name_is_used():
    # The command line starts its figure process before JAX is imported; the public
    # names are imported on first use and are all there.
    script = (
        "import sys, jaxplate\n"
        "assert 'jax' not in sys.modules, 'import jaxplate imported jax'\n"
        "names = [n for n in dir(jaxplate) if not n.startswith('_')]\n"
        "assert set(jaxplate.__all__) <= set(names)\n"
        "from jaxplate import Plate\n"
        "assert jaxplate.Plate is Plate and 'jax' in sys.modules\n"
        "for n in jaxplate.__all__:\n"
        "    getattr(jaxplate, n)\n"
        "try:\n"
        "    jaxplate.NoSuchThing\n"
        "except AttributeError as e:\n"
        "    assert 'NoSuchThing' in str(e)\n"
        "else:\n"
        "    raise SystemExit('no AttributeError')\n"
        "print(len(jaxplate.__all__))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout) >= 80
