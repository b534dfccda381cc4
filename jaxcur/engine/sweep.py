"""A vectorized hyperparameter sweep: a grid of (alpha, gamma, transition_lr) x seeds in one
jitted call, the hyperparameters batched as data like the seeds.

Grid point g, seed i runs with seed i's key, so it equals seed i of a separate run of that
point, bit for bit. Its table is `jaxcur.analysis.sweep_tables.grid_frame`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any, cast

import jax
import jax.numpy as jnp
import numpy as np

from jaxcur.config import ExperimentConfig
from jaxcur.core.params import AgentConfig, AgentParams, agent_params
from jaxcur.engine.experiment import BatchResult, run_batch, stream_batch


def grid_agents(config: ExperimentConfig, points: list[dict]) -> list[AgentConfig]:
    """The AgentConfig of every grid point: config.agent with the point's values."""
    return [dataclasses.replace(config.agent, **point) for point in points]


def run_grid(
    config: ExperimentConfig, method: str, points: list[dict], progress: bool = True
) -> BatchResult:
    """Runs `config.seeds` seeds of every grid point in one batch.

    Returns:
      The batch, grid point after grid point: row g * seeds + i is seed i of point g.
    """
    return run_batch(config, method, progress, *_grid_batch(config, points))


def stream_grid(
    config: ExperimentConfig,
    method: str,
    points: list[dict],
    consume: Callable[[BatchResult], Any],
    progress: bool = True,
) -> None:
    """`run_grid` a chunk of steps at a time (`experiment.stream_batch`): `consume` gets each
    chunk's piece, rows as `run_grid`'s; memory holds one chunk, whatever the steps."""
    stream_batch(config, method, consume, progress, *_grid_batch(config, points))


def _grid_batch(config: ExperimentConfig, points: list[dict]) -> tuple[AgentParams, Sequence[int]]:
    """The batch's params (each point's, repeated per seed) and seed ids (0..seeds-1 per
    point)."""
    agents = grid_agents(config, points)
    with jax.enable_x64(config.dtype == "float64"):
        per_point = [agent_params(agent, config.dtype) for agent in agents]
        params = AgentParams(
            *(jnp.repeat(jnp.stack(field), config.seeds) for field in zip(*per_point, strict=True))
        )
    # an int array, which run_batch takes as it takes a sequence of ints (np.asarray)
    return params, cast(Sequence[int], np.tile(np.arange(config.seeds), len(points)))
