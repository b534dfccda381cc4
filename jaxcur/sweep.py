"""A vectorized hyperparameter sweep: a grid of (alpha, gamma, transition_lr) x seeds in one
jitted call, the hyperparameters batched as data like the seeds.

Grid point g, seed i runs with seed i's key, so it equals seed i of a separate run of that
point, bit for bit.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from jaxcur import results, stats
from jaxcur.config import AgentParams, ConfigError, ExperimentConfig, agent_params, check_alpha
from jaxcur.experiment import run_batch

SWEPT = results.SWEPT_KEYS  # the numeric AgentConfig fields a grid may span


def grid_points(config: ExperimentConfig, grid: Mapping[str, Sequence[Any]]) -> list[dict]:
    """Every combination of the grid's values, each checked as an AgentConfig and its
    alpha against config.dtype (`config.check_alpha`).

    Args:
      config: supplies the values of the fields the grid leaves out.
      grid: field name -> list of values, for fields in SWEPT.
    """
    for key, values in grid.items():
        if key not in SWEPT:
            raise ConfigError(f"unknown grid key {key!r}: allowed keys are {list(SWEPT)}")
        if isinstance(values, str) or not isinstance(values, Sequence) or not values:
            raise ConfigError(f"grid.{key}={values!r} is not allowed: expected a non-empty list")
    keys = list(grid)
    points = [dict(zip(keys, values, strict=True)) for values in itertools.product(*grid.values())]
    for point in points:
        agent = dataclasses.replace(config.agent, **point)  # raises ConfigError naming a bad value
        check_alpha(agent.alpha, config.dtype)  # and an alpha the dtype cannot hold
    return points


def run_grid(
    config: ExperimentConfig, method: str, points: list[dict], progress: bool = True
) -> pd.DataFrame:
    """Runs `config.seeds` seeds of every grid point in one batch.

    Returns:
      One row per grid point and seed: the swept values, method, seed, the final distance
      and margin error, and the area under each per-seed curve (trapezoid over steps 1..T).
    """
    agents = [dataclasses.replace(config.agent, **point) for point in points]
    with jax.enable_x64(config.dtype == "float64"):
        per_point = [agent_params(agent, config.dtype) for agent in agents]
        params = AgentParams(
            *(jnp.repeat(jnp.stack(field), config.seeds) for field in zip(*per_point, strict=True))
        )
    seed_ids = np.tile(np.arange(config.seeds), len(points))
    result = run_batch(config, method, progress=progress, params=params, seed_ids=seed_ids)
    records = result.records
    frame = pd.DataFrame(
        {
            key: [getattr(agent, key) for agent in agents for _ in range(config.seeds)]
            for key in SWEPT
        }
    )
    frame["method"] = method
    frame["seed"] = seed_ids.astype(np.int32)
    values = {}
    for name in results.CURVE_METRICS:
        curve = getattr(records, name)
        values[f"final_{name}"] = curve[:, -1]
        values[f"{name}_auc"] = stats.trapezoid(curve, axis=1)  # steps 1..T, unit spacing
    for key in results.SWEEP_VALUES:
        frame[key] = values[key]
    return frame
