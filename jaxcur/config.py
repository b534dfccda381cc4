"""Typed, frozen configuration for the batch engine.

Every check runs when a config is built, so a bad value stops the program before any
work starts, with a message naming the key, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import numbers
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple, NoReturn, TypeVar, cast

import numpy as np
from omegaconf import DictConfig, OmegaConf

if TYPE_CHECKING:  # JAX is imported where arrays are made, so JAX-free modules can use this one
    import jax.numpy as jnp
    from _typeshed import DataclassInstance

METHODS = ("random", "optimistic", "curiosity")  # the paper's Fig. 5, the default methods
REWARDS = ("expected", "observed")
DTYPES = ("float32", "float64")
N_ACTIONS = 6  # paper §III-A: actions 0..5, the number of on-bits of the 5 features
# the metrics of every step (SPEC §3) that have a curve (curves.csv), lower = better; each
# must stay finite (`numerics.check_finite`)
CURVE_METRICS = ("distance", "margin_error")
TIE_TOLERANCE = 1e-6  # Q values this close are tied (SPEC §2 "Selection")
# The largest world.n_blocks. The engine unrolls loops over heights, so the compile time of
# run_batch grows with N: measured compile + first chunk (curiosity, 8 seeds, 100 steps, a
# 2-core host) 15 s at N=8, 27 s at 12, 45 s at 16, 86 s at 24, 280-410 s at 32.
MAX_BLOCKS = 16


T = TypeVar("T", bound="DataclassInstance")


class ConfigError(ValueError):
    """A config value is out of range or of the wrong kind."""


def fail(key: str, value: Any, allowed: str) -> NoReturn:
    """Raises ConfigError naming `key`, the bad `value` and what is `allowed`; a tuple is
    shown as the list it was written as (`from_mapping` makes lists tuples)."""
    if isinstance(value, tuple):
        value = list(value)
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

    @property
    def experiment(self) -> ExperimentConfig:
        """The ExperimentConfig part alone (a subclass's run options dropped): what the
        engine runs and what a run's identity is made of."""
        fields = dataclasses.fields(ExperimentConfig)
        return ExperimentConfig(**{f.name: getattr(self, f.name) for f in fields})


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
    from jaxcur.numerics import alpha_range  # here: numerics reads this module's constants

    low, high = alpha_range(dtype)
    if not low <= alpha <= high:
        fail(
            key,
            alpha,
            f"expected a number in [{low:.3g}, {high:.3g}] with dtype={dtype}, so that the "
            f"RLS prior A^-1 = I/alpha and its Sherman-Morrison products ~1/alpha^2 stay "
            f"inside {dtype}'s normal range",
        )


# ----- the entry points' configs: the Hydra schemas themselves (`schema`) ----------------------


OBJECTIVES = ("final_distance", "distance_auc")  # what a fig5 job can return (an Optuna search)


@dataclasses.dataclass(frozen=True)
class ObjectiveConfig:
    """What a fig5 job returns, for an Optuna search to minimise (configs/search.yaml)."""

    # "final_distance": the mean over seeds of the method's distance at the last step;
    # "distance_auc": the mean over seeds of its area under the distance curve, steps 1..T
    metric: str = "final_distance"
    # the method whose objective is returned; None: the run's only method or, of several,
    # the one its figures show (plots.default_method: curiosity if run, else the first)
    method: str | None = None

    def __post_init__(self) -> None:
        if self.metric not in OBJECTIVES:
            fail("objective.metric", self.metric, f"expected one of {list(OBJECTIVES)}")
        if self.method is not None and not isinstance(self.method, str):
            fail("objective.method", self.method, "expected null or a method's name")


def check_cache(value: Any, key: str = "compile_cache") -> None:
    """A compile-cache setting: "auto", "off" or a directory (`jaxcur.compile_cache`)."""
    if not isinstance(value, str) or not value.strip():
        fail(key, value, 'expected "auto", "off" or a directory')


@dataclasses.dataclass(frozen=True)
class JobConfig(ExperimentConfig):
    """An ExperimentConfig run as a job of an entry point, with how it is shown."""

    progress: bool = True  # show a progress bar (exactly true or false)
    # JAX's persistent compile cache: "auto" (JAXCUR_COMPILE_CACHE, else ~/.cache/jaxcur/xla),
    # a directory, or "off" (jaxcur.compile_cache); it changes no result
    compile_cache: str = "auto"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_bool("progress", self.progress)
        check_cache(self.compile_cache)


@dataclasses.dataclass(frozen=True)
class Fig5Config(JobConfig):
    """A fig5 job (jaxcur-fig5, configs/fig5.yaml; signals, robot_world and search build on it)."""

    # CPU devices (and threads) this job may use; None = every core. Set it when jobs share a
    # machine (hydra/launcher=joblib): keep n_jobs x cores <= the machine's cores
    cores: int | None = None
    objective: ObjectiveConfig = dataclasses.field(default_factory=ObjectiveConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.cores is not None and (not is_int(self.cores) or self.cores < 1):
            fail("cores", self.cores, "expected an integer >= 1 or null")
        method = self.objective.method
        if method is not None and method not in self.methods:
            fail(
                "objective.method",
                method,
                f"expected one of the run's methods {list(self.methods)}",
            )


SWEPT = ("alpha", "gamma", "transition_lr")  # the numeric AgentConfig fields a grid may span


@dataclasses.dataclass(frozen=True)
class GridConfig:
    """A vectorized sweep's grid: the values of each swept AgentConfig field; every
    combination runs. None: that field is not swept (agent.<field> holds its value)."""

    alpha: tuple[float, ...] | None = (0.3, 1.0, 3.0)
    gamma: tuple[float, ...] | None = (0.5, 0.9)
    transition_lr: tuple[float | None, ...] | None = (None, 0.1)  # None = 1/n

    def __post_init__(self) -> None:
        for key, values in self.items().items():
            if isinstance(values, str) or not isinstance(values, tuple) or not values:
                fail(f"grid.{key}", values, "expected a non-empty list, or null (not swept)")
        if not self.items():
            fail("grid", dataclasses.asdict(self), f"expected a list for one of {list(SWEPT)}")

    def items(self) -> dict[str, tuple]:
        """{field: values} of the swept fields, in SWEPT order."""
        return {key: getattr(self, key) for key in SWEPT if getattr(self, key) is not None}


@dataclasses.dataclass(frozen=True)
class SweepConfig(JobConfig):
    """A vectorized sweep job (jaxcur-sweep, configs/sweep.yaml): `grid` x seeds in one call."""

    grid: GridConfig = dataclasses.field(default_factory=GridConfig)
    trace_seeds: tuple[int, ...] = ()  # a sweep keeps final values only: no traces

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.trace_seeds:
            fail("trace_seeds", self.trace_seeds, "expected [] (a sweep records no traces)")
        grid_points(self, self.grid.items())  # every point's values, checked as an AgentConfig


def grid_points(config: ExperimentConfig, grid: Mapping[str, Sequence[Any]]) -> list[dict]:
    """Every combination of the grid's values, each checked as an AgentConfig and its
    alpha against config.dtype (`check_alpha`).

    Args:
      config: supplies the values of the fields the grid leaves out.
      grid: field name -> list of values, for fields in SWEPT.

    Raises:
      ConfigError: naming an unknown grid key, an empty list, or a point's bad value.
    """
    for key, values in grid.items():
        if key not in SWEPT:
            raise ConfigError(f"unknown grid key {key!r}: allowed keys are {list(SWEPT)}")
        if isinstance(values, str) or not isinstance(values, Sequence) or not values:
            fail(f"grid.{key}", values, "expected a non-empty list")
    keys = list(grid)
    points = [dict(zip(keys, values, strict=True)) for values in itertools.product(*grid.values())]
    for point in points:
        agent = dataclasses.replace(config.agent, **point)  # raises ConfigError naming a bad value
        check_alpha(agent.alpha, config.dtype)  # and an alpha the dtype cannot hold
    return points


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """A benchmark of the batch engine (jaxcur-bench, configs/bench.yaml; jaxcur.benchmark)."""

    # any registered signals; curiosity first: each case's rate is also given relative to it
    methods: tuple[str, ...] = METHODS[::-1]
    seeds: tuple[int, ...] = (1, 64, 256, 1024, 4096)  # batch sizes, a case each
    steps: int = 1000  # steps of every timed run
    dtype: str = "float32"
    repeats: int = 3  # timed runs per case; the median is reported
    reference_steps: int = 1000  # steps of the NumPy reference, on one seed
    devices: int | None = None  # CPU devices to spread the seeds over; None = one per core
    quick: bool = False  # true: a CI-sized run instead (BENCH_QUICK)
    plugins: tuple[str, ...] = ()  # modules imported first: signals of your own
    rounds: int = 1  # measure every case this often, the cases alternating; report the median
    peer_steps: int = 100  # steps of the batched NumPy peer, at each case's seeds
    job: bool = True  # also time the default job end to end, cold and warm
    job_args: tuple[str, ...] = ()  # jaxcur-fig5 overrides of the timed job; () = the default job

    def __post_init__(self) -> None:
        check_bool("quick", self.quick)
        check_bool("job", self.job)
        if isinstance(self.job_args, str) or not all(isinstance(a, str) for a in self.job_args):
            fail("job_args", self.job_args, "expected a list of jaxcur-fig5 overrides (key=value)")
        check_methods(self.methods, self.plugins)
        if (
            not isinstance(self.seeds, tuple)
            or not self.seeds
            or any(not is_int(n) or n < 1 for n in self.seeds)
        ):
            fail("seeds", self.seeds, "expected a non-empty list of integers >= 1")
        if len(set(self.seeds)) != len(self.seeds):
            fail("seeds", list(self.seeds), "expected each seed count at most once")
        for key in ("steps", "repeats", "reference_steps", "rounds", "peer_steps"):
            check_int(key, getattr(self, key), 1)
        if self.dtype not in DTYPES:
            fail("dtype", self.dtype, f"expected one of {list(DTYPES)}")
        if self.devices is not None and (not is_int(self.devices) or self.devices < 1):
            fail("devices", self.devices, "expected null (one per core) or an integer >= 1")

    def settings(self) -> dict[str, Any]:
        """The keyword arguments of `benchmark.run` (`quick` applied: BENCH_QUICK's values)."""
        chosen = dataclasses.replace(self, **BENCH_QUICK) if self.quick else self
        settings = dataclasses.asdict(chosen)
        del settings["quick"]
        return settings


# `quick=true`: CI-sized, about a minute (the timed job is a small one)
BENCH_QUICK: dict[str, Any] = {
    "methods": ("curiosity",),
    "seeds": (64,),
    "steps": 100,
    "repeats": 2,
    "reference_steps": 100,
    "peer_steps": 20,
    "job_args": ("seeds=20", "steps=100", "methods=[curiosity]"),
}


def from_mapping(cls: type[T], raw: Mapping[str, Any] | None, prefix: str = "") -> T:
    """Builds the dataclass `cls` from plain nested mappings (a resolved Hydra config, YAML).

    Fields that are dataclasses are built in turn, lists become tuples where the field is a
    tuple, a field typed `bool` takes exactly true or false (not 1 or 'yes'), and a key `cls`
    lacks is refused by name, so a typo never silently falls back to a default; the ranges
    are then checked by `cls`'s own `__post_init__`. `prefix` names the mapping in messages
    ("agent" makes a bad value read "agent.alpha=...").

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


def _optional(hint: Any) -> Any:
    """X from `X | None` (or Optional[X]); `hint` itself otherwise."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        options = [arg for arg in typing.get_args(hint) if arg is not type(None)]
        if len(options) == 1:
            return options[0]
    return hint


def _convert(hint: Any, value: Any, key: str) -> Any:
    """`value` shaped as the type `hint` asks: a dataclass built, a list made a tuple, a
    bool checked."""
    if value is None:
        return None
    hint = _optional(hint)
    origin = typing.get_origin(hint)
    if hint is bool:
        check_bool(key, value)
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
    `from_mapping(cls, ...)` checks the values' ranges next. One dataclass, one default.

    The node is typed by a plain (not frozen) twin of `cls` made from its fields, so Hydra
    can write to it; a `bool` field is left untyped there, since OmegaConf's bool would turn
    'yes', 'on' or 1 into true: `from_mapping` then takes exactly true or false.
    """
    return OmegaConf.structured(_schema_class(cls))


@functools.cache
def _schema_class(cls: type) -> type:
    """The writable twin of the dataclass `cls` that `schema` types its node by."""
    hints = typing.get_type_hints(cls)
    specs = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        if f.default_factory is not dataclasses.MISSING:

            def twin_of_made(factory: Callable[[], Any] = f.default_factory) -> Any:
                return _schema_value(factory())

            spec = dataclasses.field(default_factory=twin_of_made)
        elif dataclasses.is_dataclass(f.default):

            def twin_of_default(d: Any = f.default) -> Any:
                return _schema_value(d)

            spec = dataclasses.field(default_factory=twin_of_default)
        elif f.default is not dataclasses.MISSING:
            spec = dataclasses.field(default=f.default)
        else:
            spec = dataclasses.field()
        specs.append((f.name, _schema_hint(hints[f.name]), spec))
    twin = dataclasses.make_dataclass(cls.__name__, specs)
    twin.__doc__ = cls.__doc__
    twin.__module__ = cls.__module__
    twin.__qualname__ = f"{cls.__qualname__}"
    return twin


def _schema_hint(hint: Any) -> Any:
    """`hint` for OmegaConf: bool left untyped (Any), dataclasses made writable twins."""
    inner = _optional(hint)
    if inner is bool:
        return Any
    if dataclasses.is_dataclass(inner) and isinstance(inner, type):
        twin = _schema_class(inner)
        return twin if inner is hint else twin | None
    if typing.get_origin(inner) is dict:
        key, value = typing.get_args(inner)
        mapped = cast(Any, dict)[key, _schema_hint(value)]  # as the tuple case below
        return mapped if inner is hint else mapped | None
    if typing.get_origin(inner) is tuple:
        args = typing.get_args(inner)
        if len(args) == 2 and args[1] is Ellipsis:
            # a tuple type built at run time: `tuple` cast to Any, as mypy takes no computed
            # type arguments (the value is the very `tuple[X, ...]` alias)
            mapped = cast(Any, tuple)[_schema_hint(args[0]), ...]
            return mapped if inner is hint else mapped | None
    return hint


def _schema_value(value: Any) -> Any:
    """A default for the twin: a dataclass instance (or one held in a dict) made an instance
    of its twin."""
    if isinstance(value, dict):
        return {key: _schema_value(item) for key, item in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        twin = _schema_class(type(value))
        return twin(
            **{
                f.name: _schema_value(getattr(value, f.name))
                for f in dataclasses.fields(value)
                if f.init
            }
        )
    return value


class AgentParams(NamedTuple):
    """The agent's numeric hyperparameters as data, so a sweep can vmap over them.

    transition_lr 0 encodes the count-based rate mu = 1/n of Eq. (1).
    """

    alpha: jnp.ndarray  # []
    gamma: jnp.ndarray  # []
    transition_lr: jnp.ndarray  # []


def agent_params(agent: AgentConfig, dtype: str = "float32") -> AgentParams:
    """The numeric part of an AgentConfig as arrays of `dtype`."""
    import jax.numpy as jnp

    lr = 0.0 if agent.transition_lr is None else agent.transition_lr
    return AgentParams(
        alpha=jnp.asarray(agent.alpha, dtype),
        gamma=jnp.asarray(agent.gamma, dtype),
        transition_lr=jnp.asarray(lr, dtype),
    )
