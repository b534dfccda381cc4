"""`true_progress`: the oracle ceiling, the paper's "true" learning progress (SPEC §5).

The expected reduction of the distance ||w_s - u_s||^2 from one more try of (s, a), over the
true label distribution (P(y = sign(u.x)) = 1 - p_flip), with w'(y) = w + k (y - w.x) and
k = A^-1 x / (1 + v) from one RLS update:

    R[s, a] = ||d||^2 - E_y ||d + k e_y||^2 = -(2 E[e] d.k + E[e^2] k.k),

d = w - u, e_y = y - w.x. It reads the true model, so it runs only in simulation: on a robot
there is none, and the robot loop refuses it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from jaxcur.core import rls
from jaxcur.core.checks import ConfigError
from jaxcur.core.ops import ordered_sum
from jaxcur.core.params import AgentConfig
from jaxcur.core.signals.base import Context, Learner, Signal, register, with_absorbing_row
from jaxcur.core.world import flip_probability, margins


class Truth(NamedTuple):
    true_model: jnp.ndarray  # [N, 7] u


def table(learner: Learner, truth: Truth) -> jnp.ndarray:
    """The expected distance reduction of every pair, [N+1, 6]."""
    predictors, u = learner.predictors, truth.true_model
    w = rls.weights(predictors)  # [N, 7]
    g = rls.gains(predictors)  # [N, 6, 7], g[s, a] = A_s^-1 x_a, in closed form
    v = rls.variances(predictors)  # [N, 6], x_a . g[s, a]
    m_hat, m_true = margins(w), margins(u)  # [N, 6]
    p_flip = flip_probability(m_true)
    mean_y = (1.0 - 2.0 * p_flip) * jnp.where(m_true >= 0, 1.0, -1.0)
    mean_e = mean_y - m_hat
    mean_e2 = 1.0 - 2.0 * m_hat * mean_y + m_hat * m_hat
    d_k = ordered_sum((w - u)[:, None, :] * g) / (1.0 + v)
    k_k = ordered_sum(g * g) / ((1.0 + v) * (1.0 + v))
    return with_absorbing_row(-(2.0 * mean_e * d_k + mean_e2 * k_k))


def true_progress(config: AgentConfig) -> Signal:
    """The oracle: expected true-distance reduction of one more try."""

    def init(context: Context) -> Truth:
        if context.true_model is None:
            raise ConfigError(
                "method='true_progress' is not allowed here: it reads the true model u of "
                "the simulated world, and none was given (a robot has none)"
            )
        return Truth(context.true_model)

    return Signal(init=init, table=table, update=lambda state, transition: state)


register(
    "true_progress",
    true_progress,
    kind="expected",
    cite="oracle: expected reduction of ||w_s - u_s||^2 from one more try, read from the "
    "true model (the paper's 'true' learning progress; simulation only)",
    oracle=True,
)
