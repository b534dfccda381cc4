"""Result tables: per-step metrics, learning curves and the traced tables of a batch run."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from jaxcur.analysis import stats
from jaxcur.core.constants import CURVE_METRICS

if TYPE_CHECKING:  # annotations only: this module stays free of JAX
    from jaxcur.engine.experiment import BatchResult

ROW_KEYS = ("method", "seed", "step")  # what a row of metrics.parquet or trace.parquet is of
# trace.parquet's values per (method, seed, step, height, action), read by plots.fig7
TRACE_VALUES = ("learning_progress", "p_stable", "reward")
# a seed's summary of each curve metric: its value at the last step, its area over steps 1..T
# ("final_distance", "final_margin_error", "distance_auc", "margin_error_auc")
SWEEP_VALUES = (
    *(f"final_{name}" for name in CURVE_METRICS),
    *(f"{name}_auc" for name in CURVE_METRICS),
)
SWEEP_FIXED = ("run", "method", "seed", *SWEEP_VALUES)  # the sweep_table columns besides overrides
# The config keys that shape a run's metric: runs that differ in one are never pooled.
COMPARABLE = ("world.n_blocks", "world.max_height", "steps", "seeds", "dtype")
# Config keys that change no method's rows (how a run is chunked, traced, which methods it has).
UNSWEPT = ("chunk", "trace_seeds", "methods", "plugins", "progress", "compile_cache", "cores")


def method_column(method: str, n_rows: int, methods: Sequence[str] | None = None) -> pd.Categorical:
    """`n_rows` rows of `method`, a categorical over `methods` (default: only `method`), so
    frames of several methods concatenate into one categorical column; built from codes,
    not from a list of strings (a million rows in milliseconds rather than seconds)."""
    categories = list(methods) if methods is not None else [method]
    if method not in categories:
        raise ValueError(f"method {method!r} is not one of the job's methods {categories}")
    codes = np.full(n_rows, categories.index(method), np.int32)  # pandas narrows it
    return pd.Categorical.from_codes(codes, categories=categories)


def metrics_frame(
    method: str, result: BatchResult, methods: Sequence[str] | None = None
) -> pd.DataFrame:
    """One row per (seed, step) of one method, steps counted from 1 (SPEC §3); `method` is a
    categorical over `methods` (`method_column`)."""
    seeds, steps = result.records.state.shape
    keys = (
        method_column(method, seeds * steps, methods),
        np.repeat(np.arange(seeds, dtype=np.int32), steps),
        np.tile(np.arange(1, steps + 1, dtype=np.int32), seeds),
    )
    columns = dict(zip(ROW_KEYS, keys, strict=True))
    for name, values in result.records._asdict().items():
        columns[name] = np.asarray(values).reshape(-1)
    return pd.DataFrame(columns)


def curves_frame(method: str, result: BatchResult) -> pd.DataFrame:
    """Mean over seeds and 95% normal interval of each metric, per step from 0.

    With one seed the interval is undefined (no spread to estimate): its bounds are NaN,
    with a warning, rather than a zero-width interval that would look certain.
    """
    n_seeds = len(result.initial)
    if n_seeds < 2:
        warnings.warn(
            f"{method}: one seed gives no 95% interval; its bounds (_lo, _hi) are NaN. "
            "Run seeds >= 2 for an interval.",
            stacklevel=2,
        )
    columns: dict[str, Any] = {"step": np.arange(result.records.state.shape[1] + 1)}
    for i, name in enumerate(CURVE_METRICS):
        values = np.concatenate(
            [result.initial[:, i : i + 1], getattr(result.records, name)], axis=1
        ).astype(np.float64)
        band = stats.normal_interval(values)
        columns |= {f"{name}_mean": band.point, f"{name}_lo": band.lo, f"{name}_hi": band.hi}
    frame = pd.DataFrame(columns)
    frame.insert(0, "method", method)
    frame["n_seeds"] = n_seeds
    return frame


def tables_frame(
    method: str, seed_ids: list[int], result: BatchResult, methods: Sequence[str] | None = None
) -> pd.DataFrame:
    """Long table of the traced seeds' expected LP, P(stable) and the reward the agent plans
    on, per (step from 0, height, action).

    P(stable) is NaN at height N, where nothing can be placed.
    """
    assert result.tables is not None, "tables_frame needs a batch run with trace=True"
    progress = np.asarray(result.tables.learning_progress)  # [seeds, steps + 1, N + 1, 6]
    reward = np.asarray(result.tables.reward)  # [seeds, steps + 1, N + 1, 6]
    p_stable = np.asarray(result.tables.p_stable)  # [seeds, steps + 1, N, 6]
    p_stable = np.concatenate([p_stable, np.full_like(p_stable[:, :, :1], np.nan)], axis=2)
    seeds, steps, heights, actions = progress.shape
    grid = np.indices((seeds, steps, heights, actions)).reshape(4, -1)
    keys = (
        method_column(method, grid.shape[1], methods),
        np.asarray(seed_ids, np.int32)[grid[0]],
        grid[1].astype(np.int32),
    )
    values = (progress.reshape(-1), p_stable.reshape(-1), reward.reshape(-1))
    return pd.DataFrame(
        dict(zip(ROW_KEYS, keys, strict=True))
        | {"height": grid[2].astype(np.int32), "action": grid[3].astype(np.int32)}
        | dict(zip(TRACE_VALUES, values, strict=True))
    )
