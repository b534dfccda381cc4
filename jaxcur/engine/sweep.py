"""A vectorized hyperparameter sweep: a grid of (alpha, gamma, transition_lr) x seeds in one
jitted call, the hyperparameters batched as data like the seeds.

Grid point g, seed i runs with seed i's key, so it equals seed i of a separate run of that
point, bit for bit. Its table is `jaxcur.analysis.sweep_tables.grid_frame`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import cast

import jax
import jax.numpy as jnp
import numpy as np

from jaxcur.config import ExperimentConfig
from jaxcur.core.params import AgentConfig, AgentParams, agent_params
from jaxcur.engine.experiment import BatchResult, run_batch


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
    agents = grid_agents(config, points)
    with jax.enable_x64(config.dtype == "float64"):
        per_point = [agent_params(agent, config.dtype) for agent in agents]
        params = AgentParams(
            *(jnp.repeat(jnp.stack(field), config.seeds) for field in zip(*per_point, strict=True))
        )
    seed_ids = np.tile(np.arange(config.seeds), len(points))
    # an int array, which run_batch takes as it takes a sequence of ints (np.asarray)
    return run_batch(
        config, method, progress=progress, params=params, seed_ids=cast(Sequence[int], seed_ids)
    )
