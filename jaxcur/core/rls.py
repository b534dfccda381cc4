"""Regularized least squares (RLS), the sensory predictor of paper §III-C.

Algorithm 1 is missing from the paper's text; this is the regularized least squares of its
refs [8], [19] (SPEC §2): A = alpha I + sum x x^T, b = sum y x, w = A^-1 b, with A^-1 kept
up to date by the Sherman-Morrison formula. One predictor per placement height; the agent
vmaps these single-predictor functions over heights.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp

from jaxcur.core.ops import dot, symmetric_matvec


class RLSState(NamedTuple):
    """One predictor."""

    a_inv: jnp.ndarray  # [d, d], A^-1
    b: jnp.ndarray  # [d], sum of y x


class Predictor(NamedTuple):
    """An RLS predictor with its regularizer fixed, in the style of optax transforms."""

    init: Callable[[], RLSState]
    update: Callable[[RLSState, jnp.ndarray, jnp.ndarray], RLSState]


def rls(alpha: jnp.ndarray | float, dim: int, dtype: str = "float32") -> Predictor:
    """Builds an RLS predictor with A_0 = alpha I_dim.

    `alpha` may be a traced value, so a sweep can vmap over it.
    """

    def init() -> RLSState:
        eye = jnp.eye(dim, dtype=dtype)
        return RLSState(a_inv=eye / jnp.asarray(alpha, dtype), b=jnp.zeros(dim, dtype))

    def update(state: RLSState, x: jnp.ndarray, y: jnp.ndarray) -> RLSState:
        """Adds the sample (x, y): A^-1 <- A^-1 - (A^-1 x)(A^-1 x)^T / (1 + x^T A^-1 x)."""
        a_inv_x = symmetric_matvec(state.a_inv, x)
        v = dot(x, a_inv_x)
        # u_i u_j = u_j u_i exactly, so a symmetric A^-1 stays symmetric bit for bit.
        a_inv = state.a_inv - jnp.outer(a_inv_x, a_inv_x) / (1.0 + v)
        return RLSState(a_inv=a_inv, b=state.b + y * x)

    return Predictor(init=init, update=update)


def weights_from_counts(
    counts: jnp.ndarray, b: jnp.ndarray, alpha: jnp.ndarray | float, dtype: str = "float32"
) -> jnp.ndarray:
    """w = A^-1 b in closed form from the counts, without A^-1 (SPEC §2 allows any exact
    method), for inputs x_a = e_a + e_bias.

    A = alpha I + sum_a n_a x_a x_a^T is an arrowhead matrix [[D, n], [n^T, c]], D = diag(d),
    d_a = alpha + n_a, c = alpha + sum_a n_a; with g_a = n_a / d_a its Schur complement is
    alpha (1 + sum_a g_a). b = sum y x_a holds the label sums beta_a in its first six entries
    (their total in the bias entry), and with z_a = beta_a / d_a:

        w_bias = sum_a z_a / (1 + sum_a g_a),  w_a = z_a - g_a w_bias.

    No term grows like 1/alpha, so a small alpha costs no precision.

    Args:
      counts: n[..., a], [..., 6].
      b: [..., 7].
      alpha: broadcastable to counts.shape[:-1].

    Returns:
      [..., 7].
    """
    n = counts.shape[-1]
    counts = counts.astype(dtype)
    d = jnp.asarray(alpha, dtype)[..., None] + counts
    g, z = counts / d, b[..., :n] / d
    g_total, z_total = g[..., 0], z[..., 0]
    for a in range(1, n):  # in a fixed order: the same bits in any batch
        g_total, z_total = g_total + g[..., a], z_total + z[..., a]
    bias = z_total / (1.0 + g_total)
    return jnp.concatenate([z - g * bias[..., None], bias[..., None]], axis=-1)


def weights(state: RLSState) -> jnp.ndarray:
    """w = A^-1 b."""
    return symmetric_matvec(state.a_inv, state.b)


def margin(state: RLSState, x: jnp.ndarray) -> jnp.ndarray:
    """The RLS margin w . x; the prediction is sign(margin) (paper §III-C)."""
    return dot(weights(state), x)


def prob_stable(state: RLSState, x: jnp.ndarray) -> jnp.ndarray:
    """Predicted probability of "stable", clip((1 + w . x) / 2, 0, 1) (SPEC §2)."""
    return jnp.clip((1.0 + margin(state, x)) / 2.0, 0.0, 1.0)


def confidence(state: RLSState, x: jnp.ndarray) -> jnp.ndarray:
    """eta = sqrt(x^T A^-1 x), the confidence interval of Eq. (2)."""
    return jnp.sqrt(variance(state, x))


def variance(state: RLSState, x: jnp.ndarray) -> jnp.ndarray:
    """v = x^T A^-1 x = eta^2."""
    return dot(x, symmetric_matvec(state.a_inv, x))


def learning_progress(state: RLSState, x: jnp.ndarray) -> jnp.ndarray:
    """Eq. (4), eta^- - eta, known before trying x.

    With v = x^T A^-1 x, Sherman-Morrison gives x^T A_new^-1 x = v / (1 + v) whatever the
    label, so the progress of trying x is sqrt(v) - sqrt(v / (1 + v)) (SPEC §2).
    """
    return progress_from_variance(variance(state, x))


def progress_from_variance(v: jnp.ndarray) -> jnp.ndarray:
    """sqrt(v) - sqrt(v / (1 + v)), Eq. (4) as a function of v = x^T A^-1 x."""
    v = jnp.maximum(v, 0.0)
    root = jnp.sqrt(1.0 + v)
    # The same difference, written without cancellation for small v (float32).
    return jnp.sqrt(v) * v / (root * (1.0 + root))
