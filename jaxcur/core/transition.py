"""The learned transition model of paper Eq. (1)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class TransitionModel(NamedTuple):
    """c[s, a], a distribution over next heights, and the visit count n[s, a]."""

    probs: jnp.ndarray  # [N+1, 6, N+1], c
    counts: jnp.ndarray  # [N+1, 6] int32, n


def init(n_states: int, n_actions: int, dtype: str = "float32") -> TransitionModel:
    """Uniform c, zero counts."""
    probs = jnp.full((n_states, n_actions, n_states), 1.0 / n_states, dtype)
    return TransitionModel(probs=probs, counts=jnp.zeros((n_states, n_actions), jnp.int32))


def update(
    model: TransitionModel,
    s: jnp.ndarray,
    a: jnp.ndarray,
    s_next: jnp.ndarray,
    learning_rate: jnp.ndarray,
) -> TransitionModel:
    """Eq. (1): n += 1, c <- (1 - mu) c + mu e_{s'} at (s, a).

    Args:
      learning_rate: mu as a constant in (0, 1], or 0 for mu = 1/n (the paper's rate,
        inversely proportional to the number of transitions).
    """
    n_states, n_actions = model.counts.shape
    tried = jax.nn.one_hot(s, n_states, dtype=bool)[:, None] & jax.nn.one_hot(
        a, n_actions, dtype=bool
    )
    counts = model.counts + tried.astype(jnp.int32)
    count_rate = 1.0 / jnp.maximum(counts, 1).astype(model.probs.dtype)
    mu = jnp.where(learning_rate > 0, learning_rate, count_rate)
    mu = jnp.where(tried, mu, 0.0)[..., None]
    target = jax.nn.one_hot(s_next, n_states, dtype=model.probs.dtype)
    return TransitionModel(probs=(1.0 - mu) * model.probs + mu * target, counts=counts)
