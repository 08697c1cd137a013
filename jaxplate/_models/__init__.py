"""Internal: designs and the linear and reduced models built from them.

The public names are re-exported by `jaxplate`; README.md ("Layout") lists the modules."""
