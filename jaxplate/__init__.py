"""jaxplate: differentiable flutter analysis of plates and shallow shells in flow.

The public names are imported when first used (PEP 562 module `__getattr__`), so
`import jaxplate` and the command line start without loading JAX: the command line
starts its figure process first, and both processes import in parallel.
`from jaxplate import Plate`, `jaxplate.Plate` and `dir(jaxplate)` work as usual.
"""

import importlib

#: Public name -> the private module that defines it.
_PUBLIC = {
    "BifurcationDiagram": "._analyses.bifurcation",
    "bifurcation_diagram": "._analyses.bifurcation",
    "AbstractContinuationProblem": "._analyses.continuation",
    "Branch": "._analyses.continuation",
    "BranchEvent": "._analyses.continuation",
    "PseudoArclength": "._analyses.continuation",
    "continuation": "._analyses.continuation",
    "CriticalPoint": "._analyses.critical",
    "critical_points": "._analyses.critical",
    "solve_critical_point": "._analyses.critical",
    "CriticalCurve": "._analyses.critical_curves",
    "critical_curve": "._analyses.critical_curves",
    "CriticalSpeeds": "._analyses.critical_speeds",
    "critical_candidates": "._analyses.critical_speeds",
    "critical_speeds": "._analyses.critical_speeds",
    "ks_aggregate": "._analyses.critical_speeds",
    "PeriodicOrbitProblem": "._analyses.cycle_continuation",
    "continue_periodic_orbits": "._analyses.cycle_continuation",
    "limit_cycle_function": "._analyses.cycle_sensitivity",
    "manifold_amplitude_function": "._analyses.manifold_sensitivity",
    "EquilibriumBranch": "._analyses.equilibria",
    "EquilibriumProblem": "._analyses.equilibria",
    "equilibrium_branch": "._analyses.equilibria",
    "mirrored_branch": "._analyses.equilibria",
    "HopfManifold": "._analyses.hopf_manifold",
    "hopf_manifold": "._analyses.hopf_manifold",
    "NonlinearMode": "._analyses.nonlinear_mode",
    "nonlinear_mode": "._analyses.nonlinear_mode",
    "HopfNormalForm": "._analyses.normal_form",
    "HopfVerdict": "._analyses.normal_form",
    "first_lyapunov_coefficient": "._analyses.normal_form",
    "hopf_verdict": "._analyses.normal_form",
    "Evaluation": "._analyses.optimizer",
    "LostCandidate": "._analyses.optimizer",
    "OptimizationResult": "._analyses.optimizer",
    "optimize": "._analyses.optimizer",
    "Backbone": "._analyses.periodic",
    "LimitCycle": "._analyses.periodic",
    "PeriodicOrbit": "._analyses.periodic",
    "backbone": "._analyses.periodic",
    "limit_cycle": "._analyses.periodic",
    "periodic_orbit": "._analyses.periodic",
    "critical_speed_function": "._analyses.sensitivity",
    "elasticities": "._analyses.sensitivity",
    "Simulation": "._analyses.simulate",
    "simulate": "._analyses.simulate",
    "StabilityInterval": "._analyses.stability",
    "StabilityMap": "._analyses.stability",
    "Transition": "._analyses.stability",
    "eigenvalue_sweep": "._analyses.stability",
    "stability_map": "._analyses.stability",
    "mach_study": "._analyses.studies",
    "maximize_critical_speed": "._analyses.studies",
    "minimize_cycle_amplitude": "._analyses.studies",
    "minimize_mass": "._analyses.studies",
    "parametrize": "._analyses.studies",
    "plate_mass": "._analyses.studies",
    "SweepResult": "._analyses.sweep",
    "design_grid": "._analyses.sweep",
    "sweep": "._analyses.sweep",
    "TrackedBranches": "._analyses.tracking",
    "track_branches": "._analyses.tracking",
    "Scene": "._app.scene",
    "enable_compilation_cache": "._app.cache",
    "Design": "._models.design",
    "build": "._models.design",
    "LinearModel": "._models.linear",
    "linear_model": "._models.linear",
    "ReducedModel": "._models.reduced",
    "reduced_model": "._models.reduced",
    "AbstractCirculationBasis": "._physics.circulation.base",
    "EdgeBasis": "._physics.circulation.edge",
    "SineBasis": "._physics.circulation.sine",
    "AbstractFluid": "._physics.fluid.base",
    "FluidMatrices": "._physics.fluid.base",
    "PistonTheory": "._physics.fluid.piston",
    "PotentialFlow": "._physics.fluid.potential",
    "hypersingular_matrix": "._physics.kernels",
    "LaminatedPlate": "._physics.laminate",
    "PlyMaterial": "._physics.laminate",
    "AbstractPlate": "._physics.plate",
    "Plate": "._physics.plate",
    "geometric_stiffness": "._physics.structure",
    "rayleigh_damping": "._physics.structure",
    "structural_damping": "._physics.structure",
    "structural_mass": "._physics.structure",
    "structural_stiffness": "._physics.structure",
    "VariableThicknessPlate": "._physics.thickness",
    "VonKarmanTerms": "._physics.vonkarman",
    "vonkarman_force": "._physics.vonkarman",
    "vonkarman_terms": "._physics.vonkarman",
    "EVENTS": "._solution",
    "RESULTS": "._solution",
}


def __getattr__(name: str):
    if name == "__version__":  # on first use: importing importlib.metadata took 0.08 s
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
