"""The reduced model's vector-field Jacobian (`FrozenVectorField.jacobian`, which the
shooting's variational equations use) against autodiff of the field, for dense plate
and shell terms and for matrix-free terms."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import AIR, ALU

import jaxplate as jp


@pytest.mark.parametrize("curvature, modes, method, edges", [
    (None, (3, 2), "dense", "movable"), ((1.0, 0.5), 2, "dense", "movable"),
    ((1.0, 0.5), 2, "matrix_free", "movable"), (None, (3, 2), "matrix_free", "movable"),
    (None, (2, 3), "matrix_free", "immovable"),
])
def test_the_frozen_field_jacobian_is_its_derivative(curvature, modes, method, edges):
    rom = jp.build(jp.Design(plate=ALU, fluid=AIR, curvature=curvature, edges=edges), modes,
                   nonlinear=True, method=method)
    field = rom.frozen_vector_field(jnp.asarray(250.0))
    z = jax.random.normal(jax.random.PRNGKey(0), (2 * rom.size,))
    got = jax.jit(lambda f, y: f.jacobian(y))(field, z)
    want = jax.jacfwd(lambda y: field(0.0, y))(z)
    # the nonlinear block is not zero: the test sees the force's Jacobian
    n = rom.size
    assert float(jnp.max(jnp.abs(want[n:, :n] - field.gamma[n:, :n]))) > 1e-2
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-12, atol=1e-12)
