"""Uniform choice by largest noise, the one way jaxcur draws "uniformly among candidates"."""

from __future__ import annotations

import jax.numpy as jnp


def choose(mask: jnp.ndarray, noise: jnp.ndarray) -> jnp.ndarray:
    """Index of a uniformly random True entry of `mask`.

    The entry with the largest uniform noise among the candidates (the first on an exact
    tie), so the NumPy reference can replay the same choice from the same noise.

    Args:
      mask: [n] bool, at least one True.
      noise: [n] uniform in [0, 1).
    """
    return jnp.argmax(jnp.where(mask, noise, -1.0)).astype(jnp.int32)
