"""A vectorized hyperparameter sweep: a grid of (alpha, gamma, transition_lr) x seeds in one
jitted call, the hyperparameters batched as data like the seeds.

Grid point g, seed i runs with seed i's key, so it equals seed i of a separate run of that
point, bit for bit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import cast

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from jaxcur import results, stats
from jaxcur.config import (
    SWEPT,
    AgentParams,
    ExperimentConfig,
    agent_params,
)
from jaxcur.experiment import run_batch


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
    # an int array, which run_batch takes as it takes a sequence of ints (np.asarray)
    result = run_batch(
        config, method, progress=progress, params=params, seed_ids=cast(Sequence[int], seed_ids)
    )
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
