"""A signal of my own with a bug: its table turns NaN at every pair once it has been tried."""

import jax.numpy as jnp

from jaxcur.core import signals
from jaxcur.core.params import AgentConfig


def turns_nan(config: AgentConfig) -> signals.Signal:
    """R[s, a] = 1 until (s, a) is tried, NaN after."""

    def table(learner: signals.Learner) -> jnp.ndarray:
        tried = learner.model.counts[:-1] > 0  # [N, 6], heights 0..N-1
        return signals.with_absorbing_row(jnp.where(tried, jnp.nan, 1.0))

    return signals.expected(table)


signals.register("turns_nan", turns_nan, kind="expected", cite="NaN once a pair is tried (a bug)")
