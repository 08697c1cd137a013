"""jaxplate: differentiable flutter analysis of plates and shallow shells in moving fluid."""

import importlib.metadata

from ._plate import Plate as Plate

try:
    __version__ = importlib.metadata.version("jaxplate")
except importlib.metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0"
