"""The package's boundaries, read from its source (AST): public JAX only, and no
module reaching into another module's private names."""

import ast
import pathlib

import jaxplate

PACKAGE = pathlib.Path(jaxplate.__file__).parent


def _imports():
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                yield path, node


def _is_module(path: pathlib.Path, node: ast.ImportFrom, name: str) -> bool:
    """Whether `from <node.module> import name` (relative to `path`) names a module
    or package of jaxplate rather than a name defined in one."""
    base = path.parent
    for _ in range(node.level - 1):
        base = base.parent
    if node.module:
        base = base.joinpath(*node.module.split("."))
    return (base / f"{name}.py").is_file() or (base / name / "__init__.py").is_file()


def test_no_jax_internals_or_experimental_apis():
    found = []
    for path, node in _imports():
        names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                 else [node.module or ""] if node.level == 0 else [])
        for name in names:
            if name.startswith(("jax._src", "jax.experimental", "jaxlib")):
                found.append(f"{path.relative_to(PACKAGE)}:{node.lineno} {name}")
    assert not found, found


def test_no_module_imports_another_modules_private_names():
    found = []
    for path, node in _imports():
        if not isinstance(node, ast.ImportFrom) or node.level == 0:
            continue
        for alias in node.names:
            name = alias.name
            if name.startswith("_") and not name.startswith("__") and not _is_module(
                    path, node, name):
                found.append(f"{path.relative_to(PACKAGE)}:{node.lineno} "
                             f"{'.' * node.level}{node.module or ''}.{name}")
    assert not found, found


def test_the_checks_see_the_imports_they_look_for():
    # The walk reaches every module and recognises both kinds of import: a check
    # that saw nothing would pass vacuously.
    paths = {p for p, _ in _imports()}
    assert PACKAGE / "_analyses" / "critical.py" in paths
    assert len(paths) > 40
    relative = [(p, n) for p, n in _imports() if isinstance(n, ast.ImportFrom) and n.level]
    assert any(n.module == "defining_systems" for _, n in relative)
    # A private module is told apart from a private name.
    here = PACKAGE / "_analyses" / "critical.py"
    module = ast.parse("from .. import _solution").body[0]
    name = ast.parse("from .stability import _sweep").body[0]
    assert _is_module(here, module, "_solution")
    assert not _is_module(here, name, "_sweep")


# Layers, data flowing one way (docs/model.md, "Layout of the package"): a module
# imports from its own layer and those below it only.
_LAYERS = {"_physics": 1, "_program_store": 2, "_models": 2, "_analyses": 3, "_app": 4,
           "__init__": 5, "__main__": 5}


def _layer(parts: tuple[str, ...]) -> int:
    """The layer of the jaxplate module at `parts` (its path below the package, with
    no suffix): a base module (results vocabulary, checks, XLA options) is 0."""
    return _LAYERS.get(parts[0], 0) if parts else 5


def _target(path: pathlib.Path, node: ast.ImportFrom, name: str) -> tuple[str, ...]:
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    base = parts[:-1] if node.level else ()
    base = base[:len(base) - (node.level - 1)] if node.level > 1 else base
    if node.level == 0:
        if not (node.module or "").startswith("jaxplate"):
            return ()
        base = tuple(node.module.split(".")[1:])
    elif node.module:
        base = base + tuple(node.module.split("."))
    return base + ((name,) if _is_module(path, node, name) else ())


def test_layers_import_one_way():
    found, seen = [], 0
    for path, node in _imports():
        if not isinstance(node, ast.ImportFrom):
            continue
        own = _layer(path.relative_to(PACKAGE).with_suffix("").parts)
        for alias in node.names:
            target = _target(path, node, alias.name)
            if (node.level == 0 and not target) or alias.name.startswith("__"):
                continue  # not jaxplate, or the package's `__version__`
            seen += 1
            if _layer(target) > own:
                found.append(f"{path.relative_to(PACKAGE)}:{node.lineno} imports "
                             f"{'.'.join(target)} (layer {_layer(target)} > {own})")
    assert seen > 100  # the walk resolved the package's own imports
    assert not found, found
