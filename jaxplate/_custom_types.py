"""Type aliases used across jaxplate (jaxtyping shapes in signatures)."""

from typing import Union

import numpy as np
from jaxtyping import Array, ArrayLike, Float

RealScalarLike = Union[float, int, np.floating, ArrayLike]
Scalar = Float[Array, ""]

__all__ = ["Array", "ArrayLike", "Float", "RealScalarLike", "Scalar"]
