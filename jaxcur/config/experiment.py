"""The batch experiment's config: methods x seeds x steps of one world and agent."""

from __future__ import annotations

import dataclasses
from typing import Any

from jaxcur.core.checks import check_int, check_seed, check_unique, fail
from jaxcur.core.constants import DTYPES, METHODS
from jaxcur.core.params import AgentConfig, WorldConfig, check_alpha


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
        check_int("seeds", self.seeds, 1)
        check_int("steps", self.steps, 1)
        check_seed("seed", self.seed)
        check_int("chunk", self.chunk, 1)
        if isinstance(self.trace_seeds, str) or any(
            isinstance(k, bool) or not isinstance(k, int) or not 0 <= k < self.seeds
            for k in self.trace_seeds
        ):
            fail("trace_seeds", self.trace_seeds, f"expected a list of seeds in [0, {self.seeds})")
        check_unique("trace_seeds", self.trace_seeds)
        if self.dtype not in DTYPES:
            fail("dtype", self.dtype, f"expected one of {list(DTYPES)}")
        check_alpha(self.agent.alpha, self.dtype)
        # last: the signal registry imports JAX, so a bad number is refused without it
        check_methods(self.methods, self.plugins)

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
    from jaxcur.core import signals  # on first use: the signals import JAX (slow to load)

    signals.load(plugins)
    if isinstance(methods, str) or not isinstance(methods, (list, tuple)) or not methods:
        fail(key, methods, f"expected a non-empty list drawn from {list(signals.names())}")
    for method in methods:
        signals.check(method, key)
    if len(set(methods)) != len(methods):
        fail(key, list(methods), "expected each method at most once")
