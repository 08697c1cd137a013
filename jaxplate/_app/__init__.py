"""Internal: the command line, scenes, figures and caches.

The public names are re-exported by `jaxplate`; README.md ("Layout") lists
the modules."""
