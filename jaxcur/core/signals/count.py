"""`count`: a count-based exploration bonus, 1 / sqrt(1 + n(s, a)) (SPEC §5)."""

from __future__ import annotations

import jax.numpy as jnp

from jaxcur.core.params import AgentConfig
from jaxcur.core.signals.base import Learner, Signal, expected, register, with_absorbing_row


def count(config: AgentConfig) -> Signal:
    """R[s, a] = 1 / sqrt(1 + n[s, a]) from the transition model's visit counts."""

    def table(learner: Learner) -> jnp.ndarray:
        n = learner.model.counts[:-1].astype(learner.model.probs.dtype)
        return with_absorbing_row(1.0 / jnp.sqrt(1.0 + n))

    return expected(table)


register(
    "count",
    count,
    kind="expected",
    cite="count-based bonus 1/sqrt(1 + n(s,a)) (cf. Strehl & Littman 2008, MBIE-EB)",
)
