"""`kl`: the information gain of the transition model, after Storck, Hochreiter and
Schmidhuber (1995), "Reinforcement driven information acquisition in non-deterministic
environments" (SPEC §5).

R[s, a] = KL(c' || c) = sum_i c'_i ln(c'_i / c_i) of the Laplace estimate c_i = (n_i + 1) /
(n + N + 1) of the next height after (s, a), after vs before (s, a, s'), realised the last
time (s, a) was tried. Only n_{s'} and n change, so with K = N + 1 outcomes

    KL = ln((n + K) / (n + K + 1)) + (n_{s'} + 2) / (n + K + 1) * ln((n_{s'} + 2) / (n_{s'} + 1)).

An untried pair holds the value of a first try (n = 0). The signal keeps its own counts
n_i; the planning model stays Eq. (1).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from jaxcur.core.constants import N_ACTIONS
from jaxcur.core.params import AgentConfig
from jaxcur.core.signals.base import (
    Context,
    Signal,
    Transition,
    pair_mask,
    register,
    with_absorbing_row,
)


class KLState(NamedTuple):
    table: jnp.ndarray  # [N+1, 6], the KL realised the last time each pair was tried
    visits: jnp.ndarray  # [N+1, 6, N+1] int32, n_i: times s' = i followed (s, a)


def gain(n: jnp.ndarray, n_next: jnp.ndarray, n_states: int) -> jnp.ndarray:
    """KL(c' || c) of the Laplace estimate over `n_states` outcomes when one more s' is seen
    after `n` visits, `n_next` of them to s'."""
    total = n + n_states + 1.0
    return jnp.log1p(-1.0 / total) + (n_next + 2.0) / total * jnp.log1p(1.0 / (n_next + 1.0))


def kl(config: AgentConfig) -> Signal:
    """The KL information gain of the transition estimate."""

    def init(context: Context) -> KLState:
        n_states = context.n_blocks + 1
        zero = jnp.zeros((), context.dtype)
        first = jnp.full((context.n_blocks, N_ACTIONS), gain(zero, zero, n_states))
        visits = jnp.zeros((n_states, N_ACTIONS, n_states), jnp.int32)
        return KLState(table=with_absorbing_row(first), visits=visits)

    def update(state: KLState, t: Transition) -> KLState:
        n_states = state.table.shape[0]
        pair = pair_mask(n_states, t.s, t.a)
        seen = pair[..., None] & (jnp.arange(n_states) == t.s_next)
        dtype = state.table.dtype
        n = jnp.sum(jnp.where(pair, t.counts, 0)).astype(dtype)
        n_next = jnp.sum(jnp.where(seen, state.visits, 0)).astype(dtype)
        return KLState(
            table=jnp.where(pair, gain(n, n_next, n_states), state.table),
            visits=state.visits + seen.astype(jnp.int32),
        )

    return Signal(init=init, table=lambda learner, state: state.table, update=update)


register(
    "kl",
    kl,
    kind="observed",
    cite="KL information gain of the transition estimate (Storck, Hochreiter & Schmidhuber 1995)",
)
