"""The store of traced programs (`jaxplate._program_store`, StableHLO by `jax.export`):
what it loads computes what plain jit computes, and what it finds on disk is
checked before use: a corrupted, truncated or swapped entry is refused and
rebuilt, nothing is unpickled, files are private."""

import ast
import pathlib
import stat

import numpy as np
import pytest

import jaxplate as jp
from jaxplate import _program_store as store
from jaxplate._analyses.critical import solve_critical_point


@pytest.fixture()
def folder(tmp_path):
    path = store.enable(tmp_path)
    yield path
    store.disable()


def _model():
    return jp.build(jp.Design(jp.Plate(), jp.PotentialFlow(circulation_modes=6)), 2)


def _reference():
    store.disable()
    return solve_critical_point(_model(), "coupled_mode_flutter", 640.0, 11700.0)


def _entries(folder):
    return sorted(folder.glob("*.stablehlo"))


def _solve():
    return solve_critical_point(_model(), "coupled_mode_flutter", 640.0, 11700.0)


def _same(p, q):
    assert p.kind == q.kind and p.status == q.status
    for a, b in ((p.speed, q.speed), (p.frequency, q.frequency), (p.mode_shape, q.mode_shape),
                 (p.residual_history, q.residual_history), (p.index, q.index)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_a_stored_program_computes_what_plain_jit_computes(tmp_path):
    ref = _reference()
    folder = store.enable(tmp_path)
    try:
        built = _solve()
        assert store.stats["built"] >= 1 and _entries(folder)
        store.enable(tmp_path)  # a new session: memory cleared, programs on disk
        loaded = _solve()
        assert store.stats["loaded"] >= 1 and store.stats["built"] == 0
    finally:
        store.disable()
    _same(built, ref)
    _same(loaded, ref)
    for f in _entries(folder):
        assert stat.S_IMODE(f.stat().st_mode) == 0o600
    assert stat.S_IMODE(folder.stat().st_mode) & 0o077 == 0


@pytest.mark.parametrize("damage", ["flip", "truncate", "garbage", "swap"])
def test_a_damaged_entry_is_refused_and_rebuilt(tmp_path, damage):
    ref = _reference()
    folder = store.enable(tmp_path)
    try:
        _solve()
        _model().divergence_speeds()  # a second program, to swap with
        files = _entries(folder)
        assert len(files) >= 2
        target = files[0]
        data = target.read_bytes()
        if damage == "flip":
            i = len(data) // 2
            target.write_bytes(data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:])
        elif damage == "truncate":
            target.write_bytes(data[: len(data) // 3])
        elif damage == "garbage":
            target.write_bytes(b"\x80\x04not a program")
        else:  # a valid entry of another program under this name
            target.write_bytes(files[1].read_bytes())
        store.enable(tmp_path)
        again = _solve()
        speeds = np.asarray(_model().divergence_speeds())
        assert store.stats["built"] >= 1  # the damaged entry was rebuilt
    finally:
        store.disable()
    _same(again, ref)
    store.disable()
    np.testing.assert_array_equal(speeds, np.asarray(_model().divergence_speeds()))


def test_nothing_is_unpickled():
    # The store reads JSON and jax.export's own format only.
    source = pathlib.Path(store.__file__).read_text()
    names = {a.name for node in ast.walk(ast.parse(source))
             if isinstance(node, (ast.Import, ast.ImportFrom)) for a in node.names}
    modules = {node.module for node in ast.walk(ast.parse(source))
               if isinstance(node, ast.ImportFrom)}
    assert not ({"pickle", "cloudpickle", "dill", "marshal", "shelve"} & (names | modules))


def test_calls_it_cannot_key_run_as_plain_jit(folder):
    # A closure in the arguments has no faithful description: no entry is written.
    model = _model()  # builds (and stores) the model's own programs
    before, plain = len(_entries(folder)), store.stats["plain"]
    f = store.stored(lambda m, g: g(m.mass))
    out = f(model, lambda x: 2 * x)
    np.testing.assert_array_equal(np.asarray(out), 2 * np.asarray(model.mass))
    assert len(_entries(folder)) == before and store.stats["plain"] == plain + 1


def test_another_codes_folder_is_removed_once_unused(tmp_path):
    import os
    import time

    old = tmp_path / "0123456789abcdef01234567"
    recent = tmp_path / "fedcba9876543210fedcba98"
    for folder in (old, recent):
        folder.mkdir()
        (folder / "x.stablehlo").write_bytes(b"")
    month = time.time() - 30 * 86400
    os.utime(old, (month, month))
    try:
        current = store.enable(tmp_path)
    finally:
        store.disable()
    assert not old.exists() and recent.exists() and current.exists()


def test_the_key_holds_how_checks_run(monkeypatch):
    # A program traced with equinox's checks as NaN (the command line) must never be
    # loaded where they raise (a library user): the setting is part of the key.
    import equinox as eqx

    model = _model()
    dynamic, static = eqx.partition((model, "divergence"), eqx.is_array)
    keys = set()
    for mode in ("raise", "nan"):
        monkeypatch.setattr(store, "_EQX_ON_ERROR", mode)
        keys.add(store._key(solve_critical_point, dynamic, static))
    assert len(keys) == 2 and None not in keys


def test_a_program_that_cannot_be_exported_is_tried_once(folder, monkeypatch):
    # A host callback (equinox's checks when they raise) cannot be exported: the
    # call runs as plain jit, and the export is not attempted again on every call.
    import jax
    import jax.numpy as jnp

    tries = []
    export = jax.export.export

    def counting(*args, **kwargs):
        tries.append(1)
        return export(*args, **kwargs)

    monkeypatch.setattr(jax.export, "export", counting)
    f = store.stored(lambda x: jax.pure_callback(lambda y: np.asarray(y) + 1.0,
                                                 jax.ShapeDtypeStruct((2,), x.dtype), x))
    for _ in range(3):
        np.testing.assert_array_equal(np.asarray(f(jnp.zeros(2))), np.ones(2))
    assert len(tries) == 1 and not _entries(folder)


@pytest.mark.parametrize("on", [False, True])
def test_compiler_options_reach_xla_with_the_store_off_and_on(tmp_path, on):
    """`stored(compiler_options=...)` compiles with those options on either path: an
    option XLA does not know fails the compilation, and `QUICK_COMPILE` gives the
    numbers of the default compilation."""
    import jax
    import jax.numpy as jnp

    def f(x):
        return jnp.linalg.eigvalsh(x @ x.T + jnp.eye(3))

    x = np.arange(9.0).reshape(3, 3) / 7
    if on:
        store.enable(tmp_path)
    try:
        with pytest.raises(jax.errors.JaxRuntimeError, match="No such compile option"):
            store.stored(compiler_options={"xla_no_such_option": True})(f)(x)
        quick = store.stored(compiler_options=store.QUICK_COMPILE)(f)(x)
    finally:
        store.disable()
    np.testing.assert_allclose(np.asarray(quick), np.asarray(jax.jit(f)(x)), rtol=1e-13)


@pytest.mark.parametrize("on", [False, True])
def test_a_program_with_compiler_options_runs_inside_another_jit(tmp_path, on):
    """Inside another jit (arguments traced, or concrete ones closed over), where JAX
    refuses compiler options, the program is traced into the outer one; a stored
    entry is kept."""
    import jax
    import jax.numpy as jnp

    f = store.stored(compiler_options=store.QUICK_COMPILE)(lambda x: jnp.sin(x) * 2)
    x = np.linspace(0.0, 1.0, 4)
    if on:
        folder = store.enable(tmp_path)
    try:
        direct = f(x)
        entries = _entries(folder) if on else []
        traced = jax.jit(f)(x)
        closed = jax.jit(lambda y: f(x) + y)(0.0)
        assert not on or _entries(folder) == entries
    finally:
        store.disable()
    np.testing.assert_allclose(np.asarray(traced), np.asarray(direct), rtol=1e-15)
    np.testing.assert_allclose(np.asarray(closed), np.asarray(direct), rtol=1e-15)
