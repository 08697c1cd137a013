"""The seed's circulation basis: the plate's own sine modes (DESIGN.md section 1).

`chi_(l,m) = sin(l pi x/a) sin(m pi y/b)`. Its kernel integrals are
`jaxplate._physics.kernels`; `P` and `B` are closed-form 1-D products
(`jaxplate._physics.basis`). Sine modes vanish linearly on the edge, while the true
`gamma` behaves like the square root of the distance, so this basis converges
like `O(1/N1)` (DESIGN.md section 2.4).
"""

from ..basis import derivative_matrix, overlap_matrix
from ..kernels import hypersingular_matrix
from .base import AbstractCirculationBasis


class SineBasis(AbstractCirculationBasis):
    """Sine modes for the circulation (the seed's choice; the default)."""

    def galerkin_matrices(self, a, b, circulation_modes: int, plate_modes):
        a_mat = hypersingular_matrix(a, b, circulation_modes)
        p_mat = overlap_matrix(a, b, circulation_modes, plate_modes)
        b_mat = derivative_matrix(a, b, circulation_modes, plate_modes)
        return a_mat, p_mat, b_mat
