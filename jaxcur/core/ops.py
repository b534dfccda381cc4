"""Small contractions written as elementwise products and adds in a fixed order.

XLA vectorizes reductions and dots differently for different batch sizes, so `jnp.sum` or
`@` can round differently for a seed alone and the same seed inside a batch. Elementwise
ops cannot; these keep a seed's result independent of the batch it runs in.
"""

from __future__ import annotations

import jax.numpy as jnp


def ordered_sum(values: jnp.ndarray, axis: int = -1) -> jnp.ndarray:
    """Sum along `axis`, adding the entries one by one in index order."""
    values = jnp.moveaxis(values, axis, -1)
    total = values[..., 0]
    for i in range(1, values.shape[-1]):
        total = total + values[..., i]
    return total


def total(values: jnp.ndarray) -> jnp.ndarray:
    """Sum of all entries, in a fixed order."""
    return ordered_sum(values.reshape(-1))


def symmetric_matvec(matrix: jnp.ndarray, vector: jnp.ndarray) -> jnp.ndarray:
    """matrix @ vector for a symmetric [..., k, k] matrix, summed over its rows.

    sum_j m[j, :] v[j], which equals (m @ v) for a symmetric m; each term reads a whole row,
    which is contiguous, rather than a strided column.
    """
    total = matrix[..., 0, :] * vector[..., 0:1]
    for j in range(1, matrix.shape[-1]):
        total = total + matrix[..., j, :] * vector[..., j : j + 1]
    return total


def dot(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """a . b along the last axis."""
    return ordered_sum(a * b)


def pick(stacked: jnp.ndarray, index: jnp.ndarray) -> jnp.ndarray:
    """stacked[index] by a chain of selects: exact, and no vmapped gather (slow on CPU)."""
    chosen = stacked[0]
    for i in range(1, stacked.shape[0]):
        chosen = jnp.where(index == i, stacked[i], chosen)
    return chosen
