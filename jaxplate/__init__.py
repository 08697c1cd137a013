"""jaxplate: differentiable flutter analysis of plates and shallow shells in flow.

The public names are imported when first used (PEP 562 module `__getattr__`), so
`import jaxplate` and the command line start without loading JAX: the command line
starts its figure process first, and both processes import in parallel.
`from jaxplate import Plate`, `jaxplate.Plate` and `dir(jaxplate)` work as usual.
"""

import importlib

from ._xla_flags import avoid_known_faults

avoid_known_faults()

#: The private module -> the public names it defines.
_MODULES = {
    "._analyses.bifurcation": ("BifurcationDiagram", "bifurcation_diagram"),
    "._analyses.continuation": (
        "AbstractContinuationProblem", "Branch", "BranchEvent", "PseudoArclength", "continuation",
    ),
    "._analyses.critical": ("CriticalPoint", "critical_points", "solve_critical_point"),
    "._analyses.critical_curves": ("CriticalCurve", "critical_curve"),
    "._analyses.critical_speeds": (
        "CriticalSpeeds", "critical_candidates", "critical_speeds", "ks_aggregate",
    ),
    "._analyses.cycle_continuation": ("PeriodicOrbitProblem", "continue_periodic_orbits"),
    "._analyses.cycle_sensitivity": ("limit_cycle_function",),
    "._analyses.manifold_sensitivity": ("manifold_amplitude_function",),
    "._analyses.equilibria": (
        "EquilibriumBranch", "EquilibriumProblem", "equilibrium_branch", "mirrored_branch",
    ),
    "._analyses.hopf_manifold": ("HopfManifold", "hopf_manifold"),
    "._analyses.nonlinear_mode": ("NonlinearMode", "nonlinear_mode"),
    "._analyses.normal_form": (
        "HopfNormalForm", "HopfVerdict", "first_lyapunov_coefficient", "hopf_verdict",
    ),
    "._analyses.optimizer": ("Evaluation", "LostCandidate", "OptimizationResult", "optimize"),
    "._analyses.periodic": (
        "Backbone", "LimitCycle", "PeriodicOrbit", "backbone", "limit_cycle", "periodic_orbit",
    ),
    "._analyses.sensitivity": ("critical_speed_function", "elasticities"),
    "._analyses.simulate": ("Simulation", "simulate"),
    "._analyses.stability": (
        "StabilityInterval", "StabilityMap", "Transition", "eigenvalue_sweep", "stability_map",
    ),
    "._analyses.studies": (
        "mach_study", "maximize_critical_speed", "minimize_cycle_amplitude", "minimize_mass",
        "parametrize", "plate_mass",
    ),
    "._analyses.sweep": ("SweepResult", "design_grid", "sweep"),
    "._analyses.tracking": ("TrackedBranches", "track_branches"),
    "._app.scene": ("Scene",),
    "._app.cache": ("enable_compilation_cache",),
    "._models.design": ("Design", "build"),
    "._models.linear": ("LinearModel", "linear_model"),
    "._models.reduced": ("ReducedModel", "reduced_model"),
    "._physics.circulation.base": ("AbstractCirculationBasis",),
    "._physics.circulation.edge": ("EdgeBasis",),
    "._physics.circulation.sine": ("SineBasis",),
    "._physics.fluid.base": ("AbstractFluid", "FluidMatrices"),
    "._physics.fluid.piston": ("PistonTheory",),
    "._physics.fluid.potential": ("PotentialFlow",),
    "._physics.kernels": ("hypersingular_matrix",),
    "._physics.laminate": ("LaminatedPlate", "PlyMaterial"),
    "._physics.plate": ("AbstractPlate", "Plate"),
    "._physics.structure": (
        "geometric_stiffness", "rayleigh_damping", "structural_damping", "structural_mass",
        "structural_stiffness",
    ),
    "._physics.thickness": ("VariableThicknessPlate",),
    "._physics.vonkarman": ("VonKarmanTerms", "vonkarman_force", "vonkarman_terms"),
    "._solution": ("EVENTS", "RESULTS"),
}
#: Public name -> the private module that defines it.
_PUBLIC = {name: module for module, names in _MODULES.items() for name in names}


def __getattr__(name: str):
    if name == "__version__":  # on first use: importing importlib.metadata is not free
        from importlib import metadata

        try:
            value = metadata.version("jaxplate")
        except metadata.PackageNotFoundError:  # running from a source tree
            value = "0.0.0"
        globals()[name] = value
        return value
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'jaxplate' has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__():
    return sorted({*globals(), *_PUBLIC, "__version__"})


__all__ = sorted(_PUBLIC)
