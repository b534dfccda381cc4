"""Typed, frozen configuration for the batch engine.

Every check runs when a config is built, so a bad value stops the program before any
work starts, with a message naming the key, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import types
import typing
from collections.abc import Mapping
from typing import Any, NamedTuple, NoReturn, TypeVar

import jax.numpy as jnp
import numpy as np
from omegaconf import DictConfig, ListConfig, OmegaConf

from jaxcur.numerics import alpha_range

METHODS = ("random", "optimistic", "curiosity")  # the paper's Fig. 5, the default methods
REWARDS = ("expected", "observed")
DTYPES = ("float32", "float64")
N_ACTIONS = 6  # paper §III-A: actions 0..5, the number of on-bits of the 5 features
TIE_TOLERANCE = 1e-6  # Q values this close are tied (SPEC §2 "Selection")
# The largest world.n_blocks. The engine unrolls loops over heights, so the compile time of
# run_batch grows with N: measured compile + first chunk (curiosity, 8 seeds, 100 steps, a
# 2-core host) 15 s at N=8, 27 s at 12, 45 s at 16, 86 s at 24, 280-410 s at 32.
MAX_BLOCKS = 16


T = TypeVar("T")


class ConfigError(ValueError):
    """A config value is out of range or of the wrong kind."""


def fail(key: str, value: Any, allowed: str) -> NoReturn:
    """Raises ConfigError naming `key`, the bad `value` and what is `allowed`."""
    raise ConfigError(f"{key}={value!r} is not allowed: {allowed}")


def is_int(value: Any) -> bool:
    """Whether `value` is an integer, Python's or NumPy's (a bool is not)."""
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, numbers.Integral)


def is_real(value: Any) -> bool:
    """Whether `value` is a finite integer or float, Python's or NumPy's (a bool is not)."""
    return (
        not isinstance(value, (bool, np.bool_))
        and isinstance(value, numbers.Real)
        and math.isfinite(value)
    )


def check_int(key: str, value: Any, minimum: int) -> None:
    """Raises ConfigError unless `value` is an integer >= `minimum`."""
    if not is_int(value):
        fail(key, value, f"expected an integer >= {minimum}")
    if value < minimum:
        fail(key, value, f"expected an integer >= {minimum}")


def check_real(key: str, value: Any) -> None:
    """Raises ConfigError unless `value` is a finite number."""
    if not is_real(value):
        fail(key, value, "expected a finite number")


def check_bool(key: str, value: Any) -> None:
    """Raises ConfigError unless `value` is exactly True or False (not 1, 'yes' or 'maybe')."""
    if not isinstance(value, bool):
        fail(key, value, "expected true or false")


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """The simulated block-world (SPEC §1)."""

    n_blocks: int = 8  # N blocks
    max_height: int | None = None  # H: towers stop at H; states 0..H, placements 0..H-1; None = N

    def __post_init__(self) -> None:
        check_int("world.n_blocks", self.n_blocks, 2)
        if self.n_blocks > MAX_BLOCKS:
            fail(
                "world.n_blocks",
                self.n_blocks,
                f"expected an integer in [2, {MAX_BLOCKS}]: the compile time grows with it "
                f"(measured 15 s at 8, 45 s at 16, 86 s at 24, 280-410 s at 32 blocks)",
            )
        if self.max_height is not None and (
            not is_int(self.max_height) or not 2 <= self.max_height <= self.n_blocks
        ):
            fail(
                "world.max_height",
                self.max_height,
                f"expected null (= world.n_blocks) or an integer in [2, {self.n_blocks}] "
                f"(world.n_blocks={self.n_blocks})",
            )

    @property
    def heights(self) -> int:
        """H, the number of placement heights: max_height, or n_blocks if it is None."""
        return self.n_blocks if self.max_height is None else self.max_height


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    """The curious agent's hyperparameters (SPEC §2, paper §III-C and §IV-A)."""

    alpha: float = 1.0  # RLS regularizer: A = alpha I + sum x x^T
    gamma: float = 0.9  # LSPI discount
    transition_lr: float | None = None  # Eq. (1) mu; None = 1/n (count-based)
    reward: str = "observed"  # "observed": LP last realised (SPEC §2); "expected": recomputed
    lspi_max_iter: int = 50  # cap on policy-iteration sweeps per step

    def __post_init__(self) -> None:
        check_real("agent.alpha", self.alpha)
        if self.alpha <= 0:
            fail("agent.alpha", self.alpha, "expected a number > 0")
        check_real("agent.gamma", self.gamma)
        if not 0 <= self.gamma < 1:
            fail("agent.gamma", self.gamma, "expected a number in [0, 1)")
        if self.transition_lr is not None:
            check_real("agent.transition_lr", self.transition_lr)
            if not 0 < self.transition_lr <= 1:
                fail(
                    "agent.transition_lr",
                    self.transition_lr,
                    "expected null (mu = 1/n) or a number in (0, 1]",
                )
        if self.reward not in REWARDS:
            fail("agent.reward", self.reward, f"expected one of {list(REWARDS)}")
        check_int("agent.lspi_max_iter", self.lspi_max_iter, 1)


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    """One batch experiment: methods x seeds x steps."""

    world: WorldConfig = dataclasses.field(default_factory=WorldConfig)
    agent: AgentConfig = dataclasses.field(default_factory=AgentConfig)
    methods: tuple[str, ...] = METHODS
    seeds: int = 500
    steps: int = 2000
    seed: int = 0  # base seed; seed i of the batch uses fold_in(key(seed), i)
    dtype: str = "float32"
    chunk: int = 250  # steps per jitted scan call; the progress bar ticks once a chunk
    trace_seeds: tuple[int, ...] = (0,)  # seeds whose LP and P(stable) tables are recorded
    plugins: tuple[str, ...] = ()  # modules imported first: they register signals of their own

    def __post_init__(self) -> None:
        check_methods(self.methods, self.plugins)
        check_int("seeds", self.seeds, 1)
        check_int("steps", self.steps, 1)
        check_int("seed", self.seed, 0)
        check_int("chunk", self.chunk, 1)
        if isinstance(self.trace_seeds, str) or any(
            isinstance(k, bool) or not isinstance(k, int) or not 0 <= k < self.seeds
            for k in self.trace_seeds
        ):
            fail("trace_seeds", self.trace_seeds, f"expected a list of seeds in [0, {self.seeds})")
        if self.dtype not in DTYPES:
            fail("dtype", self.dtype, f"expected one of {list(DTYPES)}")
        check_alpha(self.agent.alpha, self.dtype)

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any]) -> ExperimentConfig:
        """Builds a config from plain nested mappings (e.g. a resolved Hydra config).

        Unknown keys are rejected by name, so a typo never silently falls back to a default.
        """
        raw = dict(raw)
        world = build(WorldConfig, raw.pop("world", {}), "world")
        agent = build(AgentConfig, raw.pop("agent", {}), "agent")
        for key in ("methods", "trace_seeds", "plugins"):
            if isinstance(raw.get(key), (list, tuple)):
                raw[key] = tuple(raw[key])
        return build(cls, raw, "", world=world, agent=agent)


def check_methods(methods: Any, plugins: Any = (), key: str = "methods") -> None:
    """Imports the `plugins` (their signals register), then checks that `methods` is a
    non-empty list of registered signals, each at most once.

    Raises:
      ConfigError: naming the bad value and the registered signals.
    """
    from jaxcur import signals  # here: the signals import this module

    signals.load(plugins)
    if isinstance(methods, str) or not isinstance(methods, (list, tuple)) or not methods:
        fail(key, methods, f"expected a non-empty list drawn from {list(signals.names())}")
    for method in methods:
        signals.check(method, key)
    if len(set(methods)) != len(methods):
        fail(key, list(methods), "expected each method at most once")


def check_alpha(alpha: float, dtype: str, key: str = "agent.alpha") -> None:
    """Refuses an alpha the RLS predictor cannot represent safely in `dtype`.

    A^-1 starts at I/alpha and a Sherman-Morrison update forms products of its entries, up
    to 4/alpha^2: the allowed range `numerics.alpha_range(dtype)` keeps 1/alpha^2 inside the
    dtype's normal range with room (float32 about [1.7e-18, 2.9e17], float64 about
    [2.4e-153, 2.1e152]). Inside it the run can still lose precision (small alpha in
    float32): `run_batch` checks that at runtime (`jaxcur.numerics`).

    Raises:
      ConfigError: naming `key`, the value, the dtype and the allowed range.
    """
    low, high = alpha_range(dtype)
    if not low <= alpha <= high:
        fail(
            key,
            alpha,
            f"expected a number in [{low:.3g}, {high:.3g}] with dtype={dtype}, so that the "
            f"RLS prior A^-1 = I/alpha and its Sherman-Morrison products ~1/alpha^2 stay "
            f"inside {dtype}'s normal range",
        )


def from_mapping(cls: type[T], raw: Mapping[str, Any] | None, prefix: str = "") -> T:
    """Builds the dataclass `cls` from plain nested mappings (a resolved Hydra config, YAML).

    Fields that are dataclasses are built in turn, lists become tuples where the field is a
    tuple, and a key `cls` lacks is refused by name, so a typo never silently falls back to a
    default; the ranges are then checked by `cls`'s own `__post_init__`. `prefix` names the
    mapping in messages ("agent" makes a bad value read "agent.alpha=...").

    Raises:
      ConfigError: naming the bad key or value and what is allowed.
    """
    if raw is None:
        raw = {}
    if not isinstance(raw, Mapping):
        fail(prefix or "config", raw, "expected a mapping of keys to values")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    for key in raw:
        if key not in names:
            where = f"{prefix}.{key}" if prefix else key
            raise ConfigError(f"unknown config key {where!r}: allowed keys are {sorted(names)}")
    return cls(
        **{
            key: _convert(hints[key], value, f"{prefix}.{key}" if prefix else key)
            for key, value in raw.items()
        }
    )


def _convert(hint: Any, value: Any, key: str) -> Any:
    """`value` shaped as the type `hint` asks: a dataclass built, a list made a tuple."""
    if value is None:
        return None
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = [arg for arg in typing.get_args(hint) if arg is not type(None)]
        if len(options) != 1:
            return value
        hint = options[0]
        origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return from_mapping(hint, value, key)
    if origin is tuple and isinstance(value, (list, tuple)):
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], item, f"{key}[{i}]") for i, item in enumerate(value))
        if len(args) == len(value):
            return tuple(
                _convert(arg, item, f"{key}[{i}]")
                for i, (arg, item) in enumerate(zip(args, value, strict=True))
            )
        return tuple(value)
    return value


def schema(cls: type) -> DictConfig:
    """`cls`'s fields, types and defaults as a writable structured config for Hydra's
    ConfigStore: Hydra checks every override's key and type against it at compose time, and
    `from_mapping(cls, ...)` checks the values' ranges next. One dataclass, one default."""
    node = OmegaConf.structured(cls)
    _writable(node)
    return node


def _writable(node: Any) -> None:
    """Clears the read-only flag OmegaConf gives a frozen dataclass's node, and its children's."""
    OmegaConf.set_readonly(node, False)
    if isinstance(node, DictConfig):
        for key in node:
            child = node._get_node(key)
            if isinstance(child, DictConfig | ListConfig):
                _writable(child)


def build(cls: type, raw: Mapping[str, Any], prefix: str, **extra: Any) -> Any:
    """`cls(**raw, **extra)`, refusing a non-mapping or a key `cls` lacks, by name."""
    if not isinstance(raw, Mapping):
        fail(prefix or "config", raw, "expected a mapping of keys to values")
    names = {f.name for f in dataclasses.fields(cls)} - set(extra)
    for key in raw:
        if key not in names:
            where = f"{prefix}.{key}" if prefix else key
            raise ConfigError(f"unknown config key {where!r}: allowed keys are {sorted(names)}")
    return cls(**raw, **extra)


class AgentParams(NamedTuple):
    """The agent's numeric hyperparameters as data, so a sweep can vmap over them.

    transition_lr 0 encodes the count-based rate mu = 1/n of Eq. (1).
    """

    alpha: jnp.ndarray  # []
    gamma: jnp.ndarray  # []
    transition_lr: jnp.ndarray  # []


def agent_params(agent: AgentConfig, dtype: str = "float32") -> AgentParams:
    """The numeric part of an AgentConfig as arrays of `dtype`."""
    lr = 0.0 if agent.transition_lr is None else agent.transition_lr
    return AgentParams(
        alpha=jnp.asarray(agent.alpha, dtype),
        gamma=jnp.asarray(agent.gamma, dtype),
        transition_lr=jnp.asarray(lr, dtype),
    )
