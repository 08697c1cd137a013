"""The eigenvalue sweep runs in fixed chunks (two compiled shapes per system and
variant, whatever the number of speeds), and a speed's eigenvalues do not depend on
the batch it was swept in."""

import jax
import jax.monitoring
import numpy as np
import pytest

import jaxplate as jp
from jaxplate._analyses.stability import _CHUNK, _SMALL_CHUNK, eigenvalue_sweep


@pytest.fixture(scope="module")
def model():
    return jp.linear_model(jp.Plate(), jp.PistonTheory(mach=2.0), 2)


def _one_by_one(system, speeds, **kw):
    return [eigenvalue_sweep(system, speeds[i:i + 1], **kw) for i in range(speeds.size)]


@pytest.mark.parametrize("n", [1, _SMALL_CHUNK + 1, 2 * _SMALL_CHUNK + 1, _CHUNK, _CHUNK + 1,
                               3 * _CHUNK + 2])
def test_batch_is_speed_by_speed(model, n):
    system = model.system()
    speeds = np.linspace(10.0, 400.0, n)
    eigs = eigenvalue_sweep(system, speeds)
    assert eigs.shape == (n, 2 * system.size)
    single = np.concatenate(_one_by_one(system, speeds))
    scale = np.max(np.abs(single))
    np.testing.assert_allclose(eigs, single, rtol=0, atol=1e-13 * scale)
    # Eigenpairs: the same eigenvalues, and each column an eigenvector of Gamma(V).
    lam, vec = eigenvalue_sweep(system, speeds, vectors=True)
    assert lam.shape == (n, 2 * system.size) and vec.shape == (n, 2 * system.size,
                                                                2 * system.size)
    np.testing.assert_allclose(lam, eigs, rtol=0, atol=1e-12 * scale)
    omega = float(system.time_scale)
    for v, lam_v, vec_v in zip(speeds, lam, vec):
        gamma = np.asarray(system.linearisation(v))
        np.testing.assert_allclose(gamma @ vec_v, vec_v * (lam_v / omega), rtol=0,
                                   atol=1e-12 * np.max(np.abs(lam_v / omega)))


def test_states_are_chunked_with_their_speeds():
    rom = jp.build(jp.Design(plate=jp.Plate()), 2, nonlinear=True)
    n = 2 * rom.size
    speeds = np.linspace(50.0, 500.0, _CHUNK + 3)
    rng = np.random.default_rng(0)
    states = 1e-2 * rng.normal(size=(speeds.size, n))
    eigs = eigenvalue_sweep(rom, speeds, states=states)
    single = np.concatenate([eigenvalue_sweep(rom, speeds[i:i + 1], states=states[i:i + 1])
                             for i in range(speeds.size)])
    np.testing.assert_allclose(eigs, single, rtol=0, atol=1e-13 * np.max(np.abs(single)))
    # Each state matters (not the last one repeated, not the flat state).
    flat = eigenvalue_sweep(rom, speeds)
    assert np.all(np.max(np.abs(eigs - flat), axis=1) > 1e-10 * np.max(np.abs(flat)))
    with pytest.raises(ValueError, match="states"):
        eigenvalue_sweep(rom, speeds, states=states[:-1])


@pytest.fixture
def sweep_programs():
    """A function giving how many programs of the sweep (`stability._sweep`) JAX has
    lowered since the fixture started (`jax.monitoring` reports each lowering)."""
    names = []

    def lowered(event, seconds, fun_name="?", **kwargs):
        if event == "/jax/core/compile/jaxpr_to_mlir_module_duration":
            names.append(fun_name)

    jax.monitoring.register_event_duration_secs_listener(lowered)
    yield lambda: names.count("jit(_sweep)")
    jax.monitoring.unregister_event_duration_listener(lowered)


def test_two_compiled_shapes_per_variant(sweep_programs):
    # A system of its own (a mode count no other test uses): nothing compiled yet.
    system = jp.linear_model(jp.Plate(), jp.PistonTheory(mach=2.0), (7, 1)).system()
    for k, vectors in enumerate((False, True)):
        # The first short and long sweeps of this system compile a program each ...
        eigenvalue_sweep(system, np.array([100.0]), vectors=vectors)
        eigenvalue_sweep(system, np.linspace(1.0, 300.0, _CHUNK), vectors=vectors)
        first = sweep_programs()
        assert first == 2 * (k + 1)
        # ... and sweeps of every other size reuse them.
        for n in (2, _CHUNK, _CHUNK + 1, 4 * _CHUNK + 1, 70, 2 * _SMALL_CHUNK + 1):
            eigenvalue_sweep(system, np.linspace(1.0, 300.0, n), vectors=vectors)
        assert sweep_programs() == first
