"""`info_gain`: the expected information gain of one label (SPEC §5).

Bayesian linear regression with unit noise and prior precision alpha has posterior
covariance A_s^-1; one more label at x shrinks its log-determinant by ln(1 + v), v =
x^T A_s^-1 x, so the expected information gain about w_s is 1/2 ln(1 + v), for every pair at
every step.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxcur.core import rls
from jaxcur.core.params import AgentConfig
from jaxcur.core.signals.base import Signal, expected, register, with_absorbing_row


def info_gain(config: AgentConfig) -> Signal:
    """R[s, a] = 1/2 ln(1 + x_a^T A_s^-1 x_a)."""
    return expected(
        lambda learner: with_absorbing_row(0.5 * jnp.log1p(rls.variances(learner.predictors)))
    )


register(
    "info_gain",
    info_gain,
    kind="expected",
    cite="expected information gain 1/2 ln(1 + v) of one label about w_s (Bayesian "
    "linear regression; cf. Storck et al. 1995, Schmidhuber 2010)",
)
