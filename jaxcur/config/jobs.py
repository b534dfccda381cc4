"""The entry points' configs: the Hydra schemas themselves (`jaxcur.config.hydra.schema`)."""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping, Sequence
from typing import Any

from jaxcur.config.experiment import ExperimentConfig, check_methods
from jaxcur.core.checks import (
    ConfigError,
    check_bool,
    check_int,
    check_seed,
    check_unique,
    fail,
    host_cores,
    is_int,
    is_real,
)
from jaxcur.core.constants import DTYPES, METHODS
from jaxcur.core.params import check_alpha, check_steps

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


@dataclasses.dataclass(frozen=True)
class ReevalConfig:
    """After an Optuna search (configs/search.yaml): the top trials and the defaults run again
    on fresh seeds, so the winner's curse is measured (`jaxcur.apps.reevaluate`)."""

    top_k: int = 3  # the best trials by their search objective to run again; 0: none
    # the base seed of the fresh runs; None: the search's seed + 1 (seeds the search never
    # saw; 0 after the largest seed)
    seed: int | None = None

    def __post_init__(self) -> None:
        check_int("reeval.top_k", self.top_k, 0)
        if self.seed is not None:
            check_seed("reeval.seed", self.seed)


def check_cache(value: Any, key: str = "compile_cache") -> None:
    """A compile-cache setting: "auto", "off" or a directory (`jaxcur.engine.compile_cache`)."""
    if not isinstance(value, str) or not value.strip():
        fail(key, value, 'expected "auto", "off" or a directory')


@dataclasses.dataclass(frozen=True)
class JobConfig(ExperimentConfig):
    """An ExperimentConfig run as a job of an entry point, with how it is shown."""

    progress: bool = True  # show a progress bar (exactly true or false)
    # JAX's persistent compile cache: "auto" (JAXCUR_COMPILE_CACHE, else ~/.cache/jaxcur/xla),
    # a directory, or "off" (jaxcur.engine.compile_cache); it changes no result
    compile_cache: str = "auto"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_bool("progress", self.progress)
        check_cache(self.compile_cache)
        check_steps(self.steps, self.chunk, self.dtype)


@dataclasses.dataclass(frozen=True)
class Fig5Config(JobConfig):
    """A fig5 job (jaxcur-fig5, configs/fig5.yaml; signals, robot_world and search build on it)."""

    # CPU devices (and threads) this job may use, at most the CPUs there are; None = every
    # core. Set it when jobs share a machine (hydra/launcher=joblib): keep n_jobs x cores <=
    # the machine's cores
    cores: int | None = None
    objective: ObjectiveConfig = dataclasses.field(default_factory=ObjectiveConfig)
    # a search's re-evaluation of its top trials on fresh seeds (configs/search.yaml)
    reeval: ReevalConfig = dataclasses.field(default_factory=ReevalConfig)
    # the most the run's tables (metrics.parquet, trace.parquet, curves.csv) may take, in GB
    # (1e9 bytes; `frames.result_size`): a larger job is refused before it starts
    max_result_gb: float = 10.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not is_real(self.max_result_gb) or self.max_result_gb <= 0:
            fail("max_result_gb", self.max_result_gb, "expected a number > 0 (GB)")
        if self.cores is not None and (not is_int(self.cores) or self.cores < 1):
            fail("cores", self.cores, "expected an integer >= 1 or null")
        if self.cores is not None and self.cores > (cpus := host_cores()):
            fail(
                "cores",
                self.cores,
                f"expected at most the {cpus} CPUs this machine gives the process, or null "
                "(every core)",
            )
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
    """Every combination of the grid's values, each value checked as its AgentConfig field
    (an alpha against config.dtype too, `check_alpha`).

    Args:
      config: supplies the values of the fields the grid leaves out.
      grid: field name -> list of values, for fields in SWEPT.

    Raises:
      ConfigError: naming the grid key (`grid.alpha`) of an unknown key, an empty list, a
        value listed twice or a bad value.
    """
    for key, values in grid.items():
        if key not in SWEPT:
            raise ConfigError(f"unknown grid key {key!r}: allowed keys are {list(SWEPT)}")
        if isinstance(values, str) or not isinstance(values, Sequence) or not values:
            fail(f"grid.{key}", values, "expected a non-empty list")
        check_unique(f"grid.{key}", values)
        for value in values:
            try:  # the fields are checked one by one (AgentConfig relates none of them)
                agent = dataclasses.replace(config.agent, **{key: value})
                check_alpha(agent.alpha, config.dtype)
            except ConfigError as error:
                fail(f"grid.{key}", values, f"its value {value!r}: {error.allowed or error}")
    keys = list(grid)
    return [dict(zip(keys, values, strict=True)) for values in itertools.product(*grid.values())]


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """A benchmark of the batch engine (jaxcur-bench, configs/bench.yaml;
    jaxcur.analysis.benchmark)."""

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
    # true: each case runs its method in the one program of all `methods`, as a job of those
    # methods does (`experiment.family`); false: in a program of its own
    shared: bool = True

    def __post_init__(self) -> None:
        check_bool("quick", self.quick)
        check_bool("job", self.job)
        check_bool("shared", self.shared)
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
