"""The store of compiled programs (`jaxplate._program_store`): a program kept by one
process and loaded by another computes what plain jit computes; its key separates
what changes the program; whatever the key cannot describe runs as plain jit."""

import json
import os
import subprocess
import sys
import textwrap

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplate as jp
from jaxplate import _program_store as store
from jaxplate._analyses.stability import _sweep
from jaxplate._app.cache import light_compilation
from jaxplate._models.linear import _compiled_dynamic_pressure, _natural_frequencies

# A small job in a fresh process: the model (kernel, fluid elimination, structure),
# the stability map, the critical points (Newton) and an elasticity (adjoint), under
# light compilation as the command line runs them. MODE: "jax" (JAX's persistent
# cache alone: plain jit), "store" (and the program store).
SCRIPT = textwrap.dedent(
    """
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    mode, root = sys.argv[1], sys.argv[2]
    jax.config.update("jax_compilation_cache_dir", root + "/jax")
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    from jaxplate import _program_store as store
    if mode == "store":
        store.enable(root + "/programs")
    import jaxplate as jp
    from jaxplate._app.cache import light_compilation
    with light_compilation(True):
        design = jp.Design(plate=jp.Plate(), fluid=jp.PotentialFlow(circulation_modes=6))
        model = jp.build(design, 2)
        smap = jp.stability_map(model, 800.0, num=21)
        points = [p for _, p in jp.critical_points(model, stability=smap) if p is not None]
        e = jp.elasticities(points[0], design, 2)
    out = {
        "freqs": [float(x) for x in model.natural_frequencies()],
        "transitions": [float(t.speed) for t in smap.transitions],
        "points": [[float(p.speed), float(p.frequency), int(p.num_steps)] for p in points],
        "elasticities": {k: float(v["elasticity"]) for k, v in e.items()},
        "stats": store.stats,
    }
    print(json.dumps(out))
    """
)


def _job(mode, root):
    # XLA's default CPU emitters for plain jit (the suite may run with the older ones,
    # tests/conftest.py); the store compiles light programs with the older ones
    # (`_program_store._LIGHT_OPTIONS`), so the comparison below spans both.
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_ENABLE_X64", "XLA_FLAGS")}
    out = subprocess.run([sys.executable, "-c", SCRIPT, mode, str(root)], env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, (out.returncode, out.stderr[-3000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_kept_program_loaded_by_another_process_computes_what_plain_jit_does(tmp_path):
    # JAX's cache is filled first, so the store builds its programs while JAX holds
    # them: what the store keeps must be compiled afresh (an executable JAX loaded
    # from its cache serialises without its kernels: "NOT_FOUND: Function ... not
    # found" when run by another process). The loading process runs no lowering at
    # all before its first LAPACK call (which segfaulted before LAPACK was bound).
    plain = _job("jax", tmp_path)  # plain jit (through JAX's cache, which it fills)
    built = _job("store", tmp_path)
    loaded = _job("store", tmp_path)
    assert built["stats"]["built"] >= 8 and built["stats"]["loaded"] == 0
    assert loaded["stats"] == {"loaded": built["stats"]["built"], "built": 0, "plain": {}}
    assert built["stats"]["plain"] == {}
    result = {k: v for k, v in built.items() if k != "stats"}
    assert {k: v for k, v in loaded.items() if k != "stats"} == result  # the same program
    # Plain jit's programs come from XLA's default emitters, the store's from the older
    # ones where this XLA has them: equal to round-off, Newton's step counts exactly.
    for name in ("freqs", "transitions"):
        np.testing.assert_allclose(result[name], plain[name], rtol=1e-12)
    np.testing.assert_allclose(np.array(result["points"])[:, :2],
                               np.array(plain["points"])[:, :2], rtol=1e-12)
    assert [p[2] for p in result["points"]] == [p[2] for p in plain["points"]]
    np.testing.assert_allclose(list(result["elasticities"].values()),
                               list(plain["elasticities"].values()), rtol=1e-10, atol=1e-12)
    assert len(plain["points"]) >= 2  # the job did solve something


def test_an_xla_without_the_light_options_compiles_without_them(enabled, monkeypatch):
    monkeypatch.setattr(store, "_light_options", {"xla_cpu_no_such_option_": False})
    a = jnp.asarray(np.diag([4.0, 9.0]))
    with light_compilation(True):
        np.testing.assert_allclose(_natural_frequencies(a, jnp.eye(2)), [2.0, 3.0],
                                   rtol=1e-14)
    assert store._light_options is None and store.stats["built"] == 1


@pytest.fixture
def enabled(tmp_path):
    folder = store.enable(tmp_path / "programs")
    yield folder
    store.disable()


def _files(folder):
    return sorted(p.name for p in folder.glob("*.pkl"))


def test_the_key_separates_shapes_dtypes_and_static_values(enabled):
    a = jnp.asarray(np.diag([4.0, 9.0]))
    m = jnp.eye(2)
    np.testing.assert_allclose(_natural_frequencies(a, m), [2.0, 3.0], rtol=1e-14)
    assert len(_files(enabled)) == 1
    _natural_frequencies(a * 2, m)  # same shapes: the same program
    assert len(_files(enabled)) == 1
    np.testing.assert_allclose(_natural_frequencies(jnp.diag(jnp.array([1.0, 4.0, 16.0])),
                                                    jnp.eye(3)), [1.0, 2.0, 4.0], rtol=1e-14)
    assert len(_files(enabled)) == 2
    # eqx.filter_jit style: a Python speed is static, so each value is a program of
    # its own, and each gives its own value (not the first one's).
    fluid, plate = jp.PotentialFlow(), jp.Plate(h=0.01)
    for speed in (100.0, 250.0):
        expected = fluid.rho * speed**2 * plate.a**3 / plate.D
        np.testing.assert_allclose(_compiled_dynamic_pressure(fluid, plate, speed), expected,
                                   rtol=1e-14)
    assert len(_files(enabled)) == 4
    # A static field (the mode count of the plate's basis is in the model's system).
    for ns in (2, 3):
        model = jp.linear_model(jp.Plate(), jp.PotentialFlow(circulation_modes=6), ns)
        speeds = jnp.linspace(0.0, 500.0, 4)
        ref = _sweep.__wrapped_plain__(model.system(), speeds, None, False)
        got = _sweep(model.system(), speeds, None, False)
        np.testing.assert_array_equal(np.asarray(got), np.asarray(ref))
    assert store.stats["plain"] == {}


def test_the_compile_settings_are_part_of_the_key(enabled):
    a, m = jnp.asarray(np.diag([4.0, 9.0])), jnp.eye(2)
    _natural_frequencies(a, m)
    with light_compilation(True):
        assert jax.config.read("jax_disable_most_optimizations")
        _natural_frequencies(a, m)
    with light_compilation(False):
        previous = jax.config.read("jax_disable_most_optimizations")
        jax.config.update("jax_disable_most_optimizations", not previous)
        try:
            _natural_frequencies(a, m)
        finally:
            jax.config.update("jax_disable_most_optimizations", previous)
    assert len(_files(enabled)) == 2  # one per optimisation setting


@store.filter_jit
def _apply(f, x):
    return f(x)


def test_what_the_key_cannot_describe_runs_as_plain_jit(enabled, monkeypatch):
    x = jnp.arange(3.0)
    # A function decorated outside the code the key covers (this test module).
    np.testing.assert_array_equal(_apply(_double, x), x * 2.0)
    assert _files(enabled) == []
    assert "outside the code the key covers" in " ".join(store.stats["plain"])
    # As if this module were jaxplate's: a closure (its captured value is not in the
    # key) still runs plain; module-level functions and builtins are keyed by name.
    monkeypatch.setattr(store, "_KEYED", (*store._KEYED, __name__))
    scale = 3.0
    np.testing.assert_array_equal(_apply(lambda y: y * scale, x), x * 3.0)
    assert _files(enabled) == []
    assert "is not a module-level function" in " ".join(store.stats["plain"])
    np.testing.assert_array_equal(_apply(_double, x), x * 2.0)
    np.testing.assert_array_equal(_apply(abs, -x), x)  # a builtin, by name
    assert len(_files(enabled)) == 2
    # Inside a trace the program is part of the outer one: nothing kept.
    y = jax.jit(lambda v: _natural_frequencies(jnp.diag(v), jnp.eye(2)))(jnp.array([4.0, 9.0]))
    np.testing.assert_allclose(y, [2.0, 3.0], rtol=1e-14)
    assert len(_files(enabled)) == 2


def _double(y):
    return 2.0 * y


def test_a_damaged_file_is_rebuilt(enabled):
    a, m = jnp.asarray(np.diag([4.0, 9.0])), jnp.eye(2)
    _natural_frequencies(a, m)
    (path,) = enabled.glob("*.pkl")
    path.write_bytes(b"not a program")
    store.enable(enabled.parent)  # a fresh process, as far as the store knows
    np.testing.assert_allclose(_natural_frequencies(a, m), [2.0, 3.0], rtol=1e-14)
    assert store.stats["built"] == 1 and store.stats["loaded"] == 0
    store.enable(enabled.parent)
    np.testing.assert_allclose(_natural_frequencies(a, m), [2.0, 3.0], rtol=1e-14)
    assert store.stats["loaded"] == 1


def test_describe_covers_modules_and_refuses_arrays_in_static_fields():
    class Holder(eqx.Module):
        value: object = eqx.field(static=True)

    def text(x):
        out = []
        store._describe(x, out, eqx.is_array)
        return "".join(out)

    # Values in full, arrays by shape and dtype only.
    assert text((1.5, jnp.zeros((2, 3)))) != text((2.5, jnp.zeros((2, 3))))
    assert text(jnp.zeros((2, 3))) == text(jnp.ones((2, 3)))
    assert text(jnp.zeros((2, 3))) != text(jnp.zeros((3, 2)))
    assert text(jnp.zeros(2)) != text(jnp.zeros(2, dtype=jnp.float32))
    assert text(1) != text(1.0) != text(True)
    assert text(jp.Plate(h=0.01)) == text(jp.Plate(h=0.02))  # h is an array field
    assert text(jp.PotentialFlow(circulation_modes=6)) != text(
        jp.PotentialFlow(circulation_modes=8))  # a static field
    with pytest.warns(UserWarning, match="static"):  # equinox warns too
        holder = Holder(np.zeros(3))
    with pytest.raises(store._NotKeyed):
        store._describe(holder, [], eqx.is_array)  # a constant baked into the program
    with pytest.raises(store._NotKeyed):
        store._describe(object(), [], eqx.is_array)


class _Listed(eqx.Module):
    items: list = eqx.field(static=True)


def test_a_modules_description_is_reused_only_while_nothing_in_it_can_change(monkeypatch):
    monkeypatch.setattr(store, "_KEYED", (*store._KEYED, __name__.split(".")[0]))

    def text(x, traced=eqx.is_array):
        out = []
        frozen = store._describe(x, out, traced)
        return "".join(out), frozen

    plate = jp.Plate(h=0.01)
    first, frozen = text(plate)
    assert frozen and id(plate) in store._described
    assert text(plate) == (first, True)  # from the memo: the same text
    # Another predicate (what is traced) is described afresh, not from the memo:
    # with nothing traced, the plate's arrays would be constants, which are refused.
    with pytest.raises(store._NotKeyed):
        text(plate, lambda x: False)
    listed = _Listed([1, 2])
    before, frozen = text(listed)
    assert not frozen and id(listed) not in store._described
    listed.items.append(3)  # a list can change in place: its text follows it
    assert text(listed)[0] != before
    key = id(plate)
    del plate
    import gc

    gc.collect()
    assert key not in store._described or store._described[key][0]() is not None


def test_prefetch_loads_what_the_same_computation_used_last_time(enabled):
    a = jnp.asarray(np.diag([4.0, 9.0]))
    assert store.prefetch("job") is None  # nothing recorded yet
    np.testing.assert_allclose(_natural_frequencies(a, jnp.eye(2)), [2.0, 3.0], rtol=1e-14)
    store.save_manifest()
    (manifest,) = (enabled / "manifests").iterdir()
    assert len(manifest.read_text().splitlines()) == 1
    store.enable(enabled.parent)  # a fresh process, as far as the store knows
    thread = store.prefetch("job")
    thread.join(timeout=120)
    assert store.stats == {"loaded": 1, "built": 0, "plain": {}}
    np.testing.assert_allclose(_natural_frequencies(a, jnp.eye(2)), [2.0, 3.0], rtol=1e-14)
    assert store.stats["loaded"] == 1  # the call found it loaded
    before = manifest.stat().st_mtime_ns
    store.save_manifest()  # the same programs: not rewritten
    assert manifest.stat().st_mtime_ns == before
    store.enable(enabled.parent)
    assert store.prefetch("another job") is None and store.stats["loaded"] == 0


def test_the_prefetch_tag_ignores_where_results_go():
    from jaxplate._app.cli import _computation, build_parser

    def tag(*argv):
        return _computation(build_parser().parse_args(list(argv)))

    assert tag("run", "--out", "a") == tag("run", "--out", "b", "--quiet")
    assert tag("stability", "--samples", "11") != tag("stability", "--samples", "21")
    assert tag("stability", "--plot", "x", "--json") == tag("stability")


def test_a_stale_version_folder_is_removed(tmp_path):
    old = tmp_path / "0123456789abcdef01234567"
    old.mkdir()
    (old / "x.pkl").write_bytes(b"")
    recent = tmp_path / "fedcba9876543210fedcba98"
    recent.mkdir()
    month = 30 * 86400
    os.utime(old, (os.stat(old).st_atime - month, os.stat(old).st_mtime - month))
    try:
        folder = store.enable(tmp_path)
    finally:
        store.disable()
    assert not old.exists() and recent.exists() and folder.exists()
