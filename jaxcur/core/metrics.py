"""Distance of the predictors to the true model (SPEC §3)."""

from __future__ import annotations

import jax.numpy as jnp

from jaxcur.core.ops import total
from jaxcur.core.world import margins


def distance(w: jnp.ndarray, true_model: jnp.ndarray) -> jnp.ndarray:
    """Sum over placement heights of ||w_s - u_s||^2, the paper's Fig. 5 measure.

    Args:
      w: predictor weights, [N, 7].
      true_model: u, [N, 7].
    """
    return total((w - true_model) ** 2)


def margin_error(w: jnp.ndarray, true_model: jnp.ndarray) -> jnp.ndarray:
    """Sum over heights and actions of (w_s . x_a - clip(u_s . x_a, -1, 1))^2.

    Identifiable, unlike `distance`: the 7 weights only ever see 6 distinct inputs, and RLS
    on +-1 labels converges to the clipped true margin.
    """
    return total((margins(w) - jnp.clip(margins(true_model), -1.0, 1.0)) ** 2)
