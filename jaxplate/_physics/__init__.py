"""Internal: plates, fluids, kernels, bases and von Karman terms.

The public names are re-exported by `jaxplate`; README.md ("Layout") lists the modules."""
