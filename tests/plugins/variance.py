"""A signal of my own, of the expected kind: the predictive variance of every pair."""

import jax.numpy as jnp

from jaxcur.core import rls, signals
from jaxcur.core.params import AgentConfig


def variance(config: AgentConfig) -> signals.Signal:
    """R[s, a] = x_a^T A_s^-1 x_a for every pair, recomputed before every choice."""

    def table(learner: signals.Learner) -> jnp.ndarray:
        # learner.predictors: each height's counts [N, 6], label sums b [N, 7] and alpha;
        # rls.variances solves x_a^T A_s^-1 x_a from them in closed form
        v = rls.variances(learner.predictors)  # [N, 6], heights 0..N-1
        return signals.with_absorbing_row(v)  # R[N, :] = 0: nothing is placed on N blocks

    return signals.expected(table)


signals.register("variance", variance, kind="expected", cite="predictive variance x^T A^-1 x")
