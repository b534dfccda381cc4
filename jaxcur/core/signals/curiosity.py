"""`curiosity`: the paper's learning progress, Eq. (4) (paper §III-C, SPEC §2).

With v = x^T A_s^-1 x, trying x shrinks the confidence eta = sqrt(v) to sqrt(v / (1 + v))
whatever the label, so LP(s, a) = sqrt(v) - sqrt(v / (1 + v)). `agent.reward` reads Eq. (4)
two ways: `observed` (default), the progress realised the last time (s, a) was tried
(untried pairs at the prior, v = 2 / alpha: "values are initialized optimistically"), or
`expected`, LP recomputed for every pair at every step.
"""

from __future__ import annotations

from jaxcur.core import rewards, rls
from jaxcur.core.params import AgentConfig
from jaxcur.core.signals.base import Signal, expected, observed, register


def curiosity(config: AgentConfig) -> Signal:
    """The paper's signal, read as `config.reward` says."""
    if config.reward == "expected":
        return expected(lambda learner: rewards.expected_progress(learner.predictors))
    return observed(
        value=lambda t: rls.learning_progress(t.before, t.x),
        # v at the prior, 1/alpha + 1/alpha as `rewards.expected_progress` reads it off A^-1
        first=lambda context: rls.progress_from_variance(2.0 * (1.0 / context.alpha)),
    )


register(
    "curiosity",
    curiosity,
    kind="observed",
    cite="learning progress of the RLS predictor, Eq. (4) (Ngo et al. 2012); "
    "agent.reward=observed (default) or expected",
)
