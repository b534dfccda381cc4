"""A signal of my own, of the expected kind: the predictive variance of every pair."""

import jax.numpy as jnp

from jaxcur.core import signals
from jaxcur.core.params import AgentConfig


def variance(config: AgentConfig) -> signals.Signal:
    """R[s, a] = x_a^T A_s^-1 x_a for every pair, recomputed before every choice."""

    def table(learner: signals.Learner) -> jnp.ndarray:
        x = jnp.hstack([jnp.eye(6), jnp.ones((6, 1))])  # x_a = onehot(a, 6) ++ [1], a row each
        v = jnp.einsum("ai,hij,aj->ha", x, learner.predictors.a_inv, x)  # [N, 6], heights 0..N-1
        return signals.with_absorbing_row(v)  # R[N, :] = 0: nothing is placed on N blocks

    return signals.expected(table)


signals.register("variance", variance, kind="expected", cite="predictive variance x^T A^-1 x")
