"""Reward tables R[s, a] over heights 0..N for the planners (SPEC §2)."""

from __future__ import annotations

import jax.numpy as jnp
from jax.typing import DTypeLike

from jaxcur.core import rls
from jaxcur.core.rls import RLSCounts


def with_absorbing_row(table: jnp.ndarray) -> jnp.ndarray:
    """Appends R[N, :] = 0: nothing can be placed on a stack of all N blocks."""
    return jnp.concatenate([table, jnp.zeros_like(table[:1])], axis=0)


def expected_progress(predictors: RLSCounts) -> jnp.ndarray:
    """R[s, a] = LP(s, a) of Eq. (4) for every pair, recomputed from the current predictors.

    Args:
      predictors: one RLS predictor per placement height, counts [N, 6].

    Returns:
      [N+1, 6].
    """
    return with_absorbing_row(rls.progress_from_variance(rls.variances(predictors)))


def optimistic(counts: jnp.ndarray, dtype: DTypeLike = "float32") -> jnp.ndarray:
    """R-max-like baseline of paper §IV-A: 1 for pairs never tried, else 0.

    Args:
      counts: n[s, a], [N+1, 6].
    """
    return with_absorbing_row((counts[:-1] == 0).astype(dtype))
