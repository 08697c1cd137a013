"""The von Karman membrane terms: cubic (plate) and quadratic/linear (shallow shell).

`base.py` holds the equations and `AbstractVonKarmanTerms`; `dense.py` and
`matrix_free.py` the two variants; `terms.py` the builders that pick one.
"""

from .base import AbstractVonKarmanTerms as AbstractVonKarmanTerms
from .dense import DenseVonKarmanTerms as DenseVonKarmanTerms
from .matrix_free import MatrixFreeVonKarmanTerms as MatrixFreeVonKarmanTerms
from .terms import DENSE_MAX_MODES as DENSE_MAX_MODES
from .terms import vonkarman_force as vonkarman_force
from .terms import vonkarman_terms as vonkarman_terms

#: The public name of the terms' type: every variant is an instance of it.
VonKarmanTerms = AbstractVonKarmanTerms
