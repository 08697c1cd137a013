"""jaxplate: differentiable flutter analysis of plates and shallow shells in flow."""

import importlib.metadata

from ._critical import CriticalPoint as CriticalPoint
from ._critical import critical_points as critical_points
from ._critical import solve_critical_point as solve_critical_point
from ._equilibria import EquilibriumBranch as EquilibriumBranch
from ._equilibria import equilibrium_branch as equilibrium_branch
from ._fluid.base import AbstractFluid as AbstractFluid
from ._fluid.base import FluidMatrices as FluidMatrices
from ._fluid.piston import PistonTheory as PistonTheory
from ._fluid.potential import PotentialFlow as PotentialFlow
from ._kernels import hypersingular_matrix as hypersingular_matrix
from ._linear import LinearModel as LinearModel
from ._linear import linear_model as linear_model
from ._plate import Plate as Plate
from ._rom import ReducedModel as ReducedModel
from ._rom import reduced_model as reduced_model
from ._scene import Scene as Scene
from ._sensitivity import critical_speed_function as critical_speed_function
from ._sensitivity import elasticities as elasticities
from ._sensitivity import parameters_of as parameters_of
from ._simulate import Simulation as Simulation
from ._simulate import simulate as simulate
from ._stability import StabilityInterval as StabilityInterval
from ._stability import StabilityMap as StabilityMap
from ._stability import Transition as Transition
from ._stability import eigenvalue_sweep as eigenvalue_sweep
from ._stability import stability_map as stability_map
from ._structure import geometric_stiffness as geometric_stiffness
from ._structure import rayleigh_damping as rayleigh_damping
from ._structure import structural_damping as structural_damping
from ._structure import structural_mass as structural_mass
from ._structure import structural_stiffness as structural_stiffness
from ._tracking import TrackedBranches as TrackedBranches
from ._tracking import track_branches as track_branches
from ._vonkarman import VonKarmanTerms as VonKarmanTerms
from ._vonkarman import vonkarman_force as vonkarman_force
from ._vonkarman import vonkarman_terms as vonkarman_terms

try:
    __version__ = importlib.metadata.version("jaxplate")
except importlib.metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0"
