"""jaxplate: differentiable flutter analysis of plates and shallow shells in flow."""

import importlib.metadata

from ._analyses.bifurcation import BifurcationDiagram as BifurcationDiagram
from ._analyses.bifurcation import bifurcation_diagram as bifurcation_diagram
from ._analyses.continuation import AbstractContinuationProblem as AbstractContinuationProblem
from ._analyses.continuation import Branch as Branch
from ._analyses.continuation import BranchEvent as BranchEvent
from ._analyses.continuation import PseudoArclength as PseudoArclength
from ._analyses.continuation import continuation as continuation
from ._analyses.critical import CriticalPoint as CriticalPoint
from ._analyses.critical import critical_points as critical_points
from ._analyses.critical import solve_critical_point as solve_critical_point
from ._analyses.critical_curves import CriticalCurve as CriticalCurve
from ._analyses.critical_curves import critical_curve as critical_curve
from ._analyses.cycle_continuation import PeriodicOrbitProblem as PeriodicOrbitProblem
from ._analyses.cycle_continuation import continue_periodic_orbits as continue_periodic_orbits
from ._analyses.cycle_sensitivity import limit_cycle_function as limit_cycle_function
from ._analyses.equilibria import EquilibriumBranch as EquilibriumBranch
from ._analyses.equilibria import EquilibriumProblem as EquilibriumProblem
from ._analyses.equilibria import equilibrium_branch as equilibrium_branch
from ._analyses.hopf_manifold import HopfManifold as HopfManifold
from ._analyses.hopf_manifold import hopf_manifold as hopf_manifold
from ._analyses.nonlinear_mode import NonlinearMode as NonlinearMode
from ._analyses.nonlinear_mode import nonlinear_mode as nonlinear_mode
from ._analyses.normal_form import HopfNormalForm as HopfNormalForm
from ._analyses.normal_form import HopfVerdict as HopfVerdict
from ._analyses.normal_form import first_lyapunov_coefficient as first_lyapunov_coefficient
from ._analyses.normal_form import hopf_verdict as hopf_verdict
from ._analyses.optimize import CriticalSpeeds as CriticalSpeeds
from ._analyses.optimize import Evaluation as Evaluation
from ._analyses.optimize import LostCandidate as LostCandidate
from ._analyses.optimize import OptimizationResult as OptimizationResult
from ._analyses.optimize import critical_candidates as critical_candidates
from ._analyses.optimize import critical_speeds as critical_speeds
from ._analyses.optimize import ks_aggregate as ks_aggregate
from ._analyses.optimize import maximize_critical_speed as maximize_critical_speed
from ._analyses.optimize import minimize_cycle_amplitude as minimize_cycle_amplitude
from ._analyses.optimize import minimize_mass as minimize_mass
from ._analyses.optimize import optimize as optimize
from ._analyses.optimize import parametrize as parametrize
from ._analyses.optimize import plate_mass as plate_mass
from ._analyses.periodic import Backbone as Backbone
from ._analyses.periodic import LimitCycle as LimitCycle
from ._analyses.periodic import PeriodicOrbit as PeriodicOrbit
from ._analyses.periodic import backbone as backbone
from ._analyses.periodic import limit_cycle as limit_cycle
from ._analyses.periodic import periodic_orbit as periodic_orbit
from ._analyses.sensitivity import critical_speed_function as critical_speed_function
from ._analyses.sensitivity import elasticities as elasticities
from ._analyses.simulate import Simulation as Simulation
from ._analyses.simulate import simulate as simulate
from ._analyses.stability import StabilityInterval as StabilityInterval
from ._analyses.stability import StabilityMap as StabilityMap
from ._analyses.stability import Transition as Transition
from ._analyses.stability import eigenvalue_sweep as eigenvalue_sweep
from ._analyses.stability import stability_map as stability_map
from ._analyses.sweep import SweepResult as SweepResult
from ._analyses.sweep import design_grid as design_grid
from ._analyses.sweep import sweep as sweep
from ._analyses.tracking import TrackedBranches as TrackedBranches
from ._analyses.tracking import track_branches as track_branches
from ._app.scene import Scene as Scene
from ._models.design import Design as Design
from ._models.design import build as build
from ._models.linear import LinearModel as LinearModel
from ._models.linear import linear_model as linear_model
from ._models.reduced import ReducedModel as ReducedModel
from ._models.reduced import reduced_model as reduced_model
from ._physics.circulation.base import AbstractCirculationBasis as AbstractCirculationBasis
from ._physics.circulation.edge import EdgeBasis as EdgeBasis
from ._physics.circulation.sine import SineBasis as SineBasis
from ._physics.fluid.base import AbstractFluid as AbstractFluid
from ._physics.fluid.base import FluidMatrices as FluidMatrices
from ._physics.fluid.piston import PistonTheory as PistonTheory
from ._physics.fluid.potential import PotentialFlow as PotentialFlow
from ._physics.kernels import hypersingular_matrix as hypersingular_matrix
from ._physics.laminate import LaminatedPlate as LaminatedPlate
from ._physics.laminate import PlyMaterial as PlyMaterial
from ._physics.plate import AbstractPlate as AbstractPlate
from ._physics.plate import Plate as Plate
from ._physics.structure import geometric_stiffness as geometric_stiffness
from ._physics.structure import rayleigh_damping as rayleigh_damping
from ._physics.structure import structural_damping as structural_damping
from ._physics.structure import structural_mass as structural_mass
from ._physics.structure import structural_stiffness as structural_stiffness
from ._physics.thickness import VariableThicknessPlate as VariableThicknessPlate
from ._physics.vonkarman import VonKarmanTerms as VonKarmanTerms
from ._physics.vonkarman import vonkarman_force as vonkarman_force
from ._physics.vonkarman import vonkarman_terms as vonkarman_terms
from ._solution import EVENTS as EVENTS
from ._solution import RESULTS as RESULTS

try:
    __version__ = importlib.metadata.version("jaxplate")
except importlib.metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0"
