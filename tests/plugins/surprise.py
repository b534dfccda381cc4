"""A signal of my own: the squared prediction error of the last try of each pair."""

import jax.numpy as jnp

from jaxcur.core import rls, signals
from jaxcur.core.params import AgentConfig


def surprise(config: AgentConfig) -> signals.Signal:
    """R[s, a] = (y - w.x)^2 at the last try of (s, a); untried pairs hold 1 (w = 0)."""

    def error(t: signals.Transition) -> jnp.ndarray:
        # t holds x, y, s, a, s_next, the predictor of height s before and after the
        # update (t.before, t.after), and the transition counts n[s, a] before it
        return (t.y - rls.margin(t.before, t.x)) ** 2

    return signals.observed(value=error, first=lambda context: 1.0)


signals.register("surprise", surprise, kind="observed", cite="squared error of the last try")
