"""Uniform choice among candidates, the one way jaxcur draws "uniformly among candidates",
and the version of the random stream it defines (SPEC §1 "Random stream").

Stream 2 draws one uniform u per choice and takes the floor(u c)-th of the c candidates in
index order (stream 1, before 2026-12-23, drew one uniform per candidate and took the
largest). A step draws 5 numbers instead of 79, and the NumPy references replay the same
choice from the same u (`jaxcur.reference`).
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxcur.core.constants import STREAM

__all__ = ["STREAM", "choose"]


def choose(mask: jnp.ndarray, noise: jnp.ndarray) -> jnp.ndarray:
    """Index of a uniformly random True entry of `mask`: the floor(u c)-th of its c True
    entries in index order (u = `noise`; clamped to the last one, so rounding cannot step
    past it).

    With u uniform on [0, 1), each candidate is taken with probability 1/c (up to the
    1/2^24 granularity of a float32 uniform). The ranks and the count are sums of 0s and 1s,
    exact in any order, so the choice is the same for a seed alone or in any batch.

    Args:
      mask: [n, *batch] bool, at least one True along axis 0.
      noise: [*batch] uniform in [0, 1).
    """
    n = mask.shape[0]
    flags = mask.astype(noise.dtype)
    # ranks[i] = True entries before entry i, as one small matrix product: sums of 0s and
    # 1s, exact in floating point whatever the summation order (so batch-independent)
    before = jnp.arange(n)[:, None] < jnp.arange(n)[None, :]
    ranks = jnp.tensordot(before.astype(noise.dtype), flags, axes=(0, 0))
    count = jnp.sum(flags, axis=0)
    k = jnp.minimum(jnp.floor(noise * count), count - 1)
    return jnp.argmax(mask & (ranks == k), axis=0).astype(jnp.int32)
