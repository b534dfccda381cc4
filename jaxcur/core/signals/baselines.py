"""The paper's baselines (§IV-A, SPEC §2): `random` and `optimistic`."""

from __future__ import annotations

import jax.numpy as jnp

from jaxcur.core import rewards
from jaxcur.core.params import AgentConfig
from jaxcur.core.signals.base import Signal, expected, register


def random(config: AgentConfig) -> Signal:
    """Uniform over the available transitions: no planning (R = 0 is recorded)."""
    return expected(lambda learner: jnp.zeros_like(learner.model.probs[..., 0]), plans=False)


def optimistic(config: AgentConfig) -> Signal:
    """R[s, a] = 1 if (s, a) was never tried, else 0, with the same LSPI and selection."""
    return expected(
        lambda learner: rewards.optimistic(learner.model.counts, learner.model.probs.dtype)
    )


register("random", random, kind="baseline", cite="uniform over available transitions (§IV-A)")
register(
    "optimistic",
    optimistic,
    kind="baseline",
    cite="R = 1 for untried pairs, else 0: optimistic initialization (§IV-A)",
)
