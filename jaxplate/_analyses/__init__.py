"""Internal: analyses on the models (critical points, maps, continuation, cycles, studies).

The public names are re-exported by `jaxplate`; README.md ("Layout") lists the modules."""
