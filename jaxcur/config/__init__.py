"""Typed, frozen configs of the batch experiment and of the entry points' jobs.

Every check runs when a config is built (`jaxcur.core.checks`), so a bad value stops the
program before any work starts. The model's own hyperparameters (`WorldConfig`,
`AgentConfig`) are the core's (`jaxcur.core.params`); this layer composes them into jobs.
OmegaConf is imported only by `jaxcur.config.hydra` (the Hydra twins), never from here.
"""

from jaxcur.config.experiment import ExperimentConfig, check_methods
from jaxcur.config.jobs import (
    BENCH_QUICK,
    OBJECTIVES,
    SWEPT,
    BenchConfig,
    Fig5Config,
    GridConfig,
    JobConfig,
    ObjectiveConfig,
    ReevalConfig,
    SweepConfig,
    check_cache,
    grid_points,
)
from jaxcur.config.mapping import from_mapping

__all__ = [
    "BENCH_QUICK",
    "OBJECTIVES",
    "SWEPT",
    "BenchConfig",
    "ExperimentConfig",
    "Fig5Config",
    "GridConfig",
    "JobConfig",
    "ObjectiveConfig",
    "ReevalConfig",
    "SweepConfig",
    "check_cache",
    "check_methods",
    "from_mapping",
    "grid_points",
]
