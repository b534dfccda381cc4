"""The signal interface: what turns an agent's learning into the reward it plans on.

A signal is a small pure object in the spirit of optax's `GradientTransformation`: three
functions over a state of its own (a NamedTuple, possibly empty), closed over its static
choices:

- `init(context) -> state`: the state before any data (the context gives the sizes, the
  dtype, the RLS prior alpha and, in simulation only, the true model);
- `table(learner, state) -> R`: the reward table `R[N+1, 6]` the planner plans on, from the
  agent's learner (predictors and transition model) and the signal's state; `R[N, :] = 0`;
- `update(state, transition) -> state`: after a transition, given what the learner's update
  saw (`x`, `y`, `s`, `a`, `s'`, the predictor of height `s` before and after, the
  transition counts before).

Signals are registered by name (`register`); every place that takes a method (fig5, the
sweeps, the benchmark, the robot loop) takes any registered name. SPEC §5 defines the two
kinds built here: *expected* (`expected(table)`: recomputed for every pair at every step) and
*observed* (`observed(value, first)`: the value realised the last time each pair was tried).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import inspect
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, NamedTuple

import jax.numpy as jnp

from jaxcur.core.checks import ConfigError
from jaxcur.core.constants import N_ACTIONS
from jaxcur.core.params import AgentConfig
from jaxcur.core.rewards import with_absorbing_row
from jaxcur.core.rls import RLSCounts
from jaxcur.core.transition import TransitionModel

KINDS = ("expected", "observed", "baseline")


class Context(NamedTuple):
    """What `init` may read."""

    n_blocks: int  # N, static: heights 0..N, predictors for 0..N-1
    dtype: str  # static: the float dtype of the learned quantities
    alpha: jnp.ndarray  # [] the RLS prior A_0 = alpha I (traced: a sweep batches it)
    true_model: jnp.ndarray | None  # [N, 7] u in simulation; None on a robot


class Learner(NamedTuple):
    """What `table` may read of the agent."""

    predictors: RLSCounts  # counts [N, 6], b [N, 7], alpha [N]; .a_inv [N, 7, 7] on request
    model: TransitionModel  # probs [N+1, 6, N+1], counts [N+1, 6]


class Transition(NamedTuple):
    """What the learner's update after (s, a, s') saw."""

    x: jnp.ndarray  # [7] x_a
    y: jnp.ndarray  # [] the label, +1 stable, -1 falling
    s: jnp.ndarray  # [] int32
    a: jnp.ndarray  # [] int32
    s_next: jnp.ndarray  # [] int32, s'
    before: RLSCounts  # the predictor of height s before the update
    after: RLSCounts  # and after it
    counts: jnp.ndarray  # [N+1, 6] int32, n[s, a] before the update


class Signal(NamedTuple):
    """An intrinsic reward: `init`, `table`, `update` (see the module docstring)."""

    init: Callable[[Context], Any]
    table: Callable[[Learner, Any], jnp.ndarray]
    update: Callable[[Any, Transition], Any]
    plans: bool = True  # False: act uniformly among the available pairs (no LSPI)


@dataclasses.dataclass(frozen=True)
class Entry:
    """A registered signal."""

    name: str
    make: Callable[[AgentConfig], Signal]  # builds the signal for the agent's static config
    kind: str  # "expected", "observed" or "baseline" (SPEC §5)
    cite: str  # one line: what it is and whose it is
    oracle: bool  # reads the true model: simulation only, refused on a robot
    module: str  # the module that registered it


_REGISTRY: dict[str, Entry] = {}


def register(
    name: str,
    make: Callable[[AgentConfig], Signal],
    *,
    kind: str,
    cite: str = "",
    oracle: bool = False,
) -> None:
    """Registers `make` (AgentConfig -> Signal) under `name`, the name every method key takes.

    Raises:
      ValueError: `name` is taken by another module's signal, or `kind` is unknown.
    """
    if kind not in KINDS:
        raise ValueError(f"kind={kind!r}: expected one of {list(KINDS)}")
    module = getattr(inspect.getmodule(make), "__name__", "?")
    known = _REGISTRY.get(name)
    if known is not None and known.module != module:
        raise ValueError(f"signal {name!r} is already registered by {known.module}")
    _REGISTRY[name] = Entry(name, make, kind, cite, oracle, module)


def names() -> tuple[str, ...]:
    """The registered names, in registration order."""
    return tuple(_REGISTRY)


def get(name: str, key: str = "method") -> Entry:
    """The entry of `name`; an unknown name is a ConfigError listing the registered ones."""
    check(name, key)
    return _REGISTRY[name]


def check(name: Any, key: str = "method") -> None:
    """Raises ConfigError, naming `key` and the registered signals, unless `name` is one."""
    if not isinstance(name, str) or name not in _REGISTRY:
        raise ConfigError(
            f"{key}={name!r} is not allowed: expected a registered signal, one of "
            f"{list(_REGISTRY)} (a signal of your own: a module that calls "
            f"jaxcur.core.signals.register, named in plugins=[...])"
        )


def load(modules: Iterable[str], key: str = "plugins") -> None:
    """Imports each plugin module (which registers its signals); a failure is a ConfigError."""
    if isinstance(modules, str):
        raise ConfigError(f"{key}={modules!r} is not allowed: expected a list of module names")
    for module in modules:
        if not isinstance(module, str) or not module:
            raise ConfigError(f"{key}: {module!r} is not allowed: expected a module name")
        try:
            importlib.import_module(module)
        except Exception as error:
            raise ConfigError(
                f"{key}: cannot import {module!r} ({type(error).__name__}: {error}); it must "
                f"be importable from the working directory or PYTHONPATH"
            ) from None


def sources(methods: Iterable[str]) -> dict[str, str]:
    """For each method registered outside jaxcur: its module and the SHA-256 of its source.

    Part of a run's identity, so that editing a signal of your own makes a new run rather
    than reusing the results of the old code.
    """
    found = {}
    for method in methods:
        entry = get(method)
        if entry.module.split(".")[0] == "jaxcur":
            continue
        module = importlib.import_module(entry.module)
        path = getattr(module, "__file__", None)
        digest = hashlib.sha256(Path(path).read_bytes()).hexdigest() if path else "unknown"
        found[method] = f"{entry.module} sha256:{digest}"
    return found


def with_sources(config: dict, methods: Iterable[str]) -> dict:
    """A run's config for its identity: `signal_sources` added if a method is a plugin's."""
    found = sources(methods)
    return config | {"signal_sources": found} if found else config


def pair_mask(n_states: int, s: jnp.ndarray, a: jnp.ndarray) -> jnp.ndarray:
    """[N+1, 6] bool, true at (s, a) only (a mask, not a scatter: scatters are slow in vmap)."""
    return (jnp.arange(n_states)[:, None] == s) & (jnp.arange(N_ACTIONS) == a)


class Empty(NamedTuple):
    """The state of a signal that keeps none."""


class Observed(NamedTuple):
    """The state of an observed signal: the value realised the last time each pair was tried."""

    table: jnp.ndarray  # [N+1, 6], R[N, :] = 0


def expected(table: Callable[[Learner], jnp.ndarray], plans: bool = True) -> Signal:
    """An expected signal: `table(learner)` recomputed before every choice; no state."""
    return Signal(
        init=lambda context: Empty(),
        table=lambda learner, state: table(learner),
        update=lambda state, transition: state,
        plans=plans,
    )


def observed(
    value: Callable[[Transition], jnp.ndarray], first: Callable[[Context], jnp.ndarray]
) -> Signal:
    """An observed signal: R[s, a] is `value(transition)` of the last try of (s, a); an
    untried pair holds `first(context)`, the value a first try at the prior realises."""

    def init(context: Context) -> Observed:
        start = jnp.full((context.n_blocks, N_ACTIONS), first(context), context.dtype)
        return Observed(with_absorbing_row(start))

    def update(state: Observed, transition: Transition) -> Observed:
        pair = pair_mask(state.table.shape[0], transition.s, transition.a)
        realised = value(transition).astype(state.table.dtype)
        return Observed(jnp.where(pair, realised, state.table))

    return Signal(init=init, table=lambda learner, state: state.table, update=update)
