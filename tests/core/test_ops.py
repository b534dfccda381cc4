"""The fixed-order contractions of jaxcur.core.ops: the right values, and the same bits for a
row alone as inside any batch."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcur.core import ops


@pytest.mark.parametrize("seed", [0, 1])
def test_contractions_match_numpy(maybe_jit, seed):
    rng = np.random.default_rng(seed)
    matrix = rng.normal(size=(3, 5, 7)).astype(np.float32)
    vector = rng.normal(size=7).astype(np.float32)
    half = rng.normal(size=(3, 7, 7)).astype(np.float32)
    symmetric = half + np.swapaxes(half, -1, -2)
    np.testing.assert_allclose(
        maybe_jit(lambda m: ops.ordered_sum(m, axis=1))(matrix),
        matrix.sum(axis=1),
        rtol=1e-5,
        atol=1e-6,
    )
    np.testing.assert_allclose(maybe_jit(ops.total)(matrix), matrix.sum(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(
        maybe_jit(ops.symmetric_matvec)(symmetric, vector),
        symmetric @ vector,
        rtol=1e-5,
        atol=1e-5,
    )
    np.testing.assert_allclose(
        maybe_jit(ops.dot)(matrix[0, 0], vector), matrix[0, 0] @ vector, rtol=1e-5, atol=1e-5
    )


def test_ordered_sum_adds_in_index_order():
    # In float32, 1 + 1e-8 + ... rounds away each small term when added left to right.
    values = jnp.asarray([1.0, *([1e-8] * 6), -1.0], jnp.float32)
    assert float(ops.ordered_sum(values)) == 0.0


@pytest.mark.parametrize("batch", [1, 3, 64])
def test_contractions_do_not_depend_on_the_batch(batch):
    rng = np.random.default_rng(0)
    matrices = jnp.asarray(rng.normal(size=(64, 7, 7)), jnp.float32)
    vectors = jnp.asarray(rng.normal(size=(64, 7)), jnp.float32)
    matvec = jax.jit(jax.vmap(ops.symmetric_matvec))
    total = jax.jit(jax.vmap(ops.total))
    np.testing.assert_array_equal(
        matvec(matrices[:batch], vectors[:batch]), matvec(matrices, vectors)[:batch]
    )
    np.testing.assert_array_equal(total(matrices[:batch]), total(matrices)[:batch])


def test_pick_is_indexing(maybe_jit):
    stacked = jnp.asarray(np.random.default_rng(0).normal(size=(5, 3, 2)), jnp.float32)
    pick = maybe_jit(ops.pick)
    for i in range(5):
        np.testing.assert_array_equal(pick(stacked, jnp.asarray(i)), stacked[i])
