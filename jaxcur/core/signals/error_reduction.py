"""`error_reduction`: prediction-error reduction on the sample just seen (SPEC §5).

After Kompella et al. and Oudeyer's IAC: R[s, a] = (y - w^T x)^2 - (y - w'^T x)^2 with w, w'
the weights of height s before and after the update on (x, y), realised the last time
(s, a) was tried; computed as (y - w^T x)^2 (1 - 1/(1 + v)^2), v = x^T A_s^-1 x, which is
the same (one RLS update moves the margin by v / (1 + v) of the error). An untried pair
holds the value of a first try at the prior (w = 0, w'^T x = 2y / (alpha + 2)):
1 - (alpha / (alpha + 2))^2.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxcur.core import rls
from jaxcur.core.params import AgentConfig
from jaxcur.core.signals.base import Signal, Transition, observed, register


def _reduction(t: Transition) -> jnp.ndarray:
    # One RLS update moves the margin to w'.x = w.x + v / (1 + v) (y - w.x), v = x^T A^-1 x,
    # so the squared error shrinks by the factor 1 / (1 + v)^2.
    before = (t.y - rls.margin(t.before, t.x)) ** 2
    v = rls.variance(t.before, t.x)
    return before * (1.0 - 1.0 / ((1.0 + v) * (1.0 + v)))


def error_reduction(config: AgentConfig) -> Signal:
    """R[s, a] = the squared-error reduction of the last try of (s, a)."""
    return observed(
        value=_reduction, first=lambda context: 1.0 - (context.alpha / (context.alpha + 2.0)) ** 2
    )


register(
    "error_reduction",
    error_reduction,
    kind="observed",
    cite="prediction-error reduction on the sample just seen (after Kompella et al. 2012; "
    "Oudeyer et al. 2007, IAC)",
)
