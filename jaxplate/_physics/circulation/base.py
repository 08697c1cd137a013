"""The interface every circulation basis implements.

The potential jump `gamma = phi_+ - phi_-` across the plate is expanded in `N1 x N1`
modes `chi_l`; the fluid model needs three Galerkin matrices of that basis against
the plate's sine modes `psi_r` (DESIGN.md section 3):

- `A[n, l] = (1/4 pi) f.p. int int chi_n chi_l / r^3` (the kernel integrals of
  the hypersingular operator, symmetric negative definite),
- `P[n, r] = <chi_n, psi_r>` (kinematics of the plate velocity),
- `B[n, r] = <chi_n, d/dx psi_r>` (kinematics of the slope times speed).

Every basis must vanish on the plate's edge, so the weak form of `A` applies and
the load projection `<psi_s, d/dx chi_l> = -B^T` follows by parts.
"""

import abc

import equinox as eqx
from jaxtyping import Array, Float


class AbstractCirculationBasis(eqx.Module):
    """A family of circulation modes; the mode count is the fluid's `circulation_modes`."""

    @abc.abstractmethod
    def galerkin_matrices(
        self, a, b, circulation_modes: int, plate_modes
    ) -> tuple[Float[Array, "m m"], Float[Array, "m n"], Float[Array, "m n"]]:
        """`(A, P, B)` for `circulation_modes^2` circulation modes and the sine plate
        modes `plate_modes` (an int `n` for `n x n`, or a pair `(nx, ny)`, mode
        `(i, j)` at `(i - 1) ny + (j - 1)`) on the plate `[0, a] x [0, b]`."""
