"""The agent: RLS predictors, transition model, LSPI and selection (paper §III-C, SPEC §2),
rewarded by any registered signal (`jaxcur.core.signals`, SPEC §5).

`make_agent(...)` fixes the static choices (sizes, method, reward kind) and returns pure
functions for one agent; the experiment vmaps them over seeds. Given several methods it
returns one agent for all of them, the method chosen at call time (`which`), so that one
compiled program serves every method of a job (`make_agent`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
from typing import Any, NamedTuple, cast

import jax
import jax.numpy as jnp

from jaxcur.core import lspi, rewards, rls, signals, transition, world
from jaxcur.core.constants import N_ACTIONS, TIE_TOLERANCE
from jaxcur.core.ops import pick
from jaxcur.core.params import AgentConfig, AgentParams
from jaxcur.core.rls import RLSCounts
from jaxcur.core.sampling import choose
from jaxcur.core.transition import TransitionModel
from jaxcur.core.world import features


class AgentState(NamedTuple):
    """Everything the agent has learned."""

    predictors: RLSCounts  # counts [N, 6], b [N, 7], alpha [N]: one predictor per height
    model: TransitionModel  # probs [N+1, 6, N+1], counts [N+1, 6]
    policy: jnp.ndarray  # [N+1] int32, the last LSPI policy (warm start)
    # the signal's own state (a NamedTuple; `jaxcur.core.signals`); an agent of several
    # methods keeps a tuple of them, one per method
    signal: Any


class Tables(NamedTuple):
    """What the agent believes after a step, for the paper's Fig. 7 (recorded on request)."""

    learning_progress: jnp.ndarray  # [H+1, 6], expected LP of every pair, Eq. (4)
    p_stable: jnp.ndarray  # [H, 6], predicted P(stable) of every pair
    reward: jnp.ndarray  # [H+1, 6], the signal's table R the agent plans on next


def tables(agent: AgentState, reward: Callable[[AgentState], jnp.ndarray]) -> Tables:
    """The learning-progress, prediction and reward tables of the current agent.

    Args:
      reward: the agent's reward table (`Agent.reward`); for `curiosity` with the default
        `agent.reward=observed` it is the LP realised at each pair's last try, which drops
        exactly when the pair is tried (the paper's Fig. 7 left).
    """
    w = jax.vmap(rls.weights)(agent.predictors)
    p_stable = jnp.clip((1.0 + world.margins(w)) / 2.0, 0.0, 1.0)
    return Tables(
        learning_progress=rewards.expected_progress(agent.predictors),
        p_stable=p_stable,
        reward=reward(agent),
    )


def check_table(method: str, table: Any, n_states: int) -> None:
    """Refuses a signal's reward table that is not [N+1, 6] floats, naming the signal, when it
    is traced (shapes are static): a plug-in's wrong table would otherwise fail deep inside
    selection with a broadcasting error.

    Raises:
      ValueError: naming the method, the table's shape and dtype, and what is expected.
    """
    shape, dtype = jnp.shape(table), jnp.result_type(table)
    if shape == (n_states, N_ACTIONS) and jnp.issubdtype(dtype, jnp.floating):
        return
    hint = ""
    if shape == (n_states - 1, N_ACTIONS):
        hint = (
            f"; a table of the {n_states - 1} placement heights lacks the absorbing row: "
            "return signals.with_absorbing_row(table)"
        )
    raise ValueError(
        f"signal {method!r}: its reward table is {list(shape)} {dtype}, expected "
        f"[{n_states}, {N_ACTIONS}] floats (one row per state 0..{n_states - 1}, the last, "
        f"absorbing, all 0){hint}"
    )


class Decision(NamedTuple):
    """The transition chosen at one step."""

    state: jnp.ndarray  # [] int32, placement height s
    action: jnp.ndarray  # [] int32, a
    q: jnp.ndarray  # [N+1, 6], the values it was chosen by
    reward: jnp.ndarray  # [N+1, 6], the reward table planned on


class Agent(NamedTuple):
    """An agent's pure functions. `act`, `observe` and `reward` take the method as a last
    argument `which` (an int32 scalar, the method's index in `methods`; default 0); an
    agent of one method ignores it."""

    init: Callable[..., AgentState]
    act: Callable[..., tuple[AgentState, Decision]]
    observe: Callable[..., AgentState]
    reward: Callable[..., jnp.ndarray]  # the table R[N+1, 6] the agent plans on now
    methods: tuple[str, ...] = ()


def select(noise: jnp.ndarray, q: jnp.ndarray, available: jnp.ndarray) -> tuple:
    """Largest Q among the available transitions, ties within TIE_TOLERANCE broken uniformly.

    Args:
      noise: [] uniform, the choice among the tied pairs (`sampling.choose`).
      q: [N+1, 6].
      available: [N+1, 6] bool.

    Returns:
      (s, a), int32 scalars.
    """
    best = jnp.max(jnp.where(available, q, -jnp.inf))
    tied = available & (q >= best - TIE_TOLERANCE)
    flat = choose(tied.reshape(-1), noise)
    return flat // N_ACTIONS, flat % N_ACTIONS


def make_agent(
    n_blocks: int, config: AgentConfig, method: str | Sequence[str], dtype: str = "float32"
) -> Agent:
    """Builds the agent for one method, or one agent for several.

    Several methods share everything but their signal: the predictors, the model, LSPI and
    selection are one computation, and each signal's table and update are computed and the
    one of method `which` kept by a select (exact), so one program runs any of them with the
    same bits as the method's own agent. Planning is skipped, by a `lax.cond` on `which`
    (unbatched), for the methods that do not plan (`random`).

    Args:
      n_blocks: N; predictors for heights 0..N-1, states 0..N.
      config: its static fields (reward kind, LSPI cap) are read here; the numeric ones
        come in as AgentParams at call time.
      method: a registered signal (`jaxcur.core.signals.names()`), or a sequence of them.
      dtype: float dtype of all learned quantities.

    Raises:
      ConfigError: a method is not a registered signal.
    """
    methods = (method,) if isinstance(method, str) else tuple(method)
    if not methods or len(set(methods)) != len(methods):
        raise ValueError(f"methods {list(methods)}: expected one or more distinct signals")
    n_states = n_blocks + 1
    made = [signals.get(name).make(config) for name in methods]
    alone = len(methods) == 1
    plans = [signal.plans for signal in made]

    def init(params: AgentParams, true_model: jnp.ndarray | None = None) -> AgentState:
        """The agent before any data; `true_model` (simulation only) is for oracle signals."""
        predictor = rls.rls_counts(params.alpha, dtype).init()
        predictors = jax.tree.map(lambda leaf: jnp.stack([leaf] * n_blocks), predictor)
        context = signals.Context(n_blocks, dtype, params.alpha, true_model)
        states = tuple(signal.init(context) for signal in made)
        return AgentState(
            predictors=predictors,
            model=transition.init(n_states, N_ACTIONS, dtype),
            policy=jnp.zeros(n_states, jnp.int32),
            signal=states[0] if alone else states,
        )

    def own_states(state: AgentState) -> tuple:
        return (state.signal,) if alone else state.signal

    def reward_table(state: AgentState, which: jnp.ndarray | int = 0) -> jnp.ndarray:
        learner = signals.Learner(state.predictors, state.model)
        table = None
        for i, (name, signal, own) in enumerate(zip(methods, made, own_states(state), strict=True)):
            mine = signal.table(learner, own)
            check_table(name, mine, n_states)
            table = mine if table is None else jnp.where(which == i, mine, table)
        return cast("jnp.ndarray", table)

    def act(
        noise: jnp.ndarray,
        state: AgentState,
        available: jnp.ndarray,
        params: AgentParams,
        which: jnp.ndarray | int = 0,
    ) -> tuple[AgentState, Decision]:
        """Plans with LSPI on the current model and reward and picks a transition.

        Args:
          noise: [] uniform, this step's selection draw.
          available: [N+1, 6] bool, the available transitions.
          which: the method, its index in `methods` (unbatched).
        """
        if jnp.shape(noise) != ():
            raise ValueError(
                f"the selection noise is one uniform (shape ()), got shape {jnp.shape(noise)}: "
                "stream 2 draws one number per choice (SPEC §1)"
            )
        reward = reward_table(state, which)

        def planned(policy: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
            plan = lspi.plan(state.model.probs, reward, params.gamma, policy, config.lspi_max_iter)
            return plan.q, plan.policy

        def unplanned(policy: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
            return jnp.zeros_like(reward), policy

        if all(plans):
            q, policy = planned(state.policy)
        elif not any(plans):
            q, policy = unplanned(state.policy)
        else:
            q, policy = jax.lax.cond(jnp.asarray(plans)[which], planned, unplanned, state.policy)
        state = state._replace(policy=policy)
        s, a = select(noise, q, available)
        return state, Decision(state=s, action=a, q=q, reward=reward)

    def observe(
        state: AgentState,
        s: jnp.ndarray,
        a: jnp.ndarray,
        stable: jnp.ndarray,
        s_next: jnp.ndarray,
        params: AgentParams,
        which: jnp.ndarray | int = 0,
    ) -> AgentState:
        """Updates the predictor of height s with (x_a, y) and the model with (s, a, s')."""
        x = features(a, dtype)
        y = jnp.where(stable, 1.0, -1.0).astype(dtype)
        predictor = rls.rls_counts(params.alpha, dtype)
        # Selects, not gathers and scatters: those run serially under vmap on CPU.
        own = jax.tree.map(lambda leaf: pick(leaf, s), state.predictors)
        updated = predictor.update(own, x, y)
        # Height s gets x_a and y x_a added, every other height zeros: the same sums, and
        # one elementwise update of the stack instead of a select per height.
        at_s = (jnp.arange(n_blocks) == s).astype(dtype)[:, None]
        predictors = predictor.update(state.predictors, at_s * x, y)
        seen = signals.Transition(x, y, s, a, s_next, own, updated, state.model.counts)
        if alone:
            signal_state = made[0].update(state.signal, seen)
        else:
            # every method's update computed, the one of `which` kept (the others' states
            # are never read by this run)
            signal_state = tuple(
                jax.tree.map(partial(jnp.where, which == i), signal.update(old, seen), old)
                for i, (signal, old) in enumerate(zip(made, state.signal, strict=True))
            )
        return state._replace(
            predictors=predictors,
            model=transition.update(state.model, s, a, s_next, params.transition_lr),
            signal=signal_state,
        )

    return Agent(init=init, act=act, observe=observe, reward=reward_table, methods=methods)
