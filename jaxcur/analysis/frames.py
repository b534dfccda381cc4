"""Result tables: per-step metrics, learning curves and the traced tables of a batch run."""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import pandas as pd

from jaxcur.analysis import stats
from jaxcur.core.constants import CURVE_METRICS, N_ACTIONS
from jaxcur.io import files

if TYPE_CHECKING:  # annotations only: this module stays free of JAX
    import pyarrow.parquet as pq

    from jaxcur.config import ExperimentConfig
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
UNSWEPT = (
    "chunk",
    "trace_seeds",
    "methods",
    "plugins",
    "progress",
    "compile_cache",
    "cores",
    "max_result_gb",
)
# bytes a row takes in memory, besides its float columns: metrics.parquet's method code (1),
# seed, step, state, action, next_state (4 each), outcome (1); trace.parquet's method code,
# seed, step, height, action
METRICS_ROW_BYTES, METRICS_FLOATS = 22, len(CURVE_METRICS)
TRACE_ROW_BYTES, TRACE_FLOATS = 17, len(TRACE_VALUES)
CURVES_ROW_BYTES = 160  # a curves.csv line: 127 bytes on average in the default job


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
    """One row per (seed, step) of one method, steps counted from 1 (SPEC §3; a piece's from
    its start + 1); `method` is a categorical over `methods` (`method_column`)."""
    seeds, steps = result.records.state.shape
    first = result.start + 1
    keys = (
        method_column(method, seeds * steps, methods),
        np.repeat(np.arange(seeds, dtype=np.int32), steps),
        np.tile(np.arange(first, first + steps, dtype=np.int32), seeds),
    )
    columns = dict(zip(ROW_KEYS, keys, strict=True))
    for name, values in result.records._asdict().items():
        columns[name] = np.asarray(values).reshape(-1)
    return pd.DataFrame(columns)


def curves_frame(method: str, result: BatchResult) -> pd.DataFrame:
    """Mean over seeds and 95% normal interval of each metric, per step from 0 (a piece's
    from its `first_step`: each step's rows are those of the whole run).

    With one seed the interval is undefined (no spread to estimate): its bounds are NaN,
    with a warning (once: in a run's first piece), rather than a zero-width interval that
    would look certain.
    """
    n_seeds = len(result.initial)
    if n_seeds < 2 and not result.start:
        warnings.warn(
            f"{method}: one seed gives no 95% interval; its bounds (_lo, _hi) are NaN. "
            "Run seeds >= 2 for an interval.",
            stacklevel=2,
        )
    n_steps = result.records.state.shape[1]
    step_0 = 0 if result.start else 1  # the step-0 column, in a run's first piece only
    columns: dict[str, Any] = {"step": result.first_step + np.arange(n_steps + step_0)}
    for i, name in enumerate(CURVE_METRICS):
        values = np.concatenate(
            [result.initial[:, i : i + step_0], getattr(result.records, name)], axis=1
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
    on, per (step from 0, or a piece's from its `first_step`, height, action).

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
        (result.first_step + grid[1]).astype(np.int32),
    )
    values = (progress.reshape(-1), p_stable.reshape(-1), reward.reshape(-1))
    return pd.DataFrame(
        dict(zip(ROW_KEYS, keys, strict=True))
        | {"height": grid[2].astype(np.int32), "action": grid[3].astype(np.int32)}
        | dict(zip(TRACE_VALUES, values, strict=True))
    )


class ResultSize(NamedTuple):
    """What a fig5 run writes: rows per table and, above what the files take (parquet
    compresses: the default job's metrics.parquet is a third of it), their bytes."""

    rows: dict[str, int]  # file name -> rows
    bytes: int

    def describe(self) -> str:
        """'2.3 GB (metrics.parquet: 75,000,000 rows, ...)'."""
        tables = ", ".join(f"{name}: {rows:,} rows" for name, rows in self.rows.items())
        return f"{self.bytes / 1e9:.3g} GB ({tables})"


def result_size(config: ExperimentConfig) -> ResultSize:
    """The rows and bytes of a run's metrics.parquet, trace.parquet and curves.csv."""
    n_float = np.dtype(config.dtype).itemsize
    n_methods, steps = len(config.methods), config.steps
    rows = {
        "metrics.parquet": n_methods * config.seeds * steps,
        "trace.parquet": n_methods
        * len(config.trace_seeds)
        * (steps + 1)
        * (config.world.heights + 1)
        * N_ACTIONS,
        "curves.csv": n_methods * (steps + 1),
    }
    size = (
        rows["metrics.parquet"] * (METRICS_ROW_BYTES + METRICS_FLOATS * n_float)
        + rows["trace.parquet"] * (TRACE_ROW_BYTES + TRACE_FLOATS * n_float)
        + rows["curves.csv"] * CURVES_ROW_BYTES
    )
    return ResultSize(rows, size)


class ParquetParts:
    """A parquet file written one frame at a time, each frame its own row group(s), so the
    whole table is never in memory; it reads back as the frames concatenated. Use it as a
    context manager (the file is complete once it closes); it writes nothing until a first
    frame. A full disk or a permission error names `name` (default: `path`; for a temporary
    path, the file it becomes), as `files.WriteError`."""

    def __init__(self, path: str | os.PathLike, name: str | os.PathLike | None = None) -> None:
        self.path = path
        self.name = path if name is None else name
        self._writer: pq.ParquetWriter | None = None

    def append(self, frame: pd.DataFrame) -> None:
        """Adds `frame`'s rows; every frame has the first one's columns and dtypes."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pandas(frame, preserve_index=False)
        with files.naming(self.name):
            if self._writer is None:
                self._writer = pq.ParquetWriter(self.path, table.schema)
            self._writer.write_table(table)

    def __enter__(self) -> ParquetParts:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._writer is not None:
            with files.naming(self.name):
                self._writer.close()


def read_table(path: str | os.PathLike, columns: list[str] | None = None) -> pd.DataFrame:
    """A run's metrics.parquet or trace.parquet (`files.read_parquet`), its rows in the order
    of one table: by method (in the run's order), seed and step, then as written (a trace's
    height and action). A run writes them a chunk of steps at a time, each chunk's rows by
    seed then step; the sort key columns are read even where `columns` leaves them out."""
    wanted = None if columns is None else [*columns, *(k for k in ROW_KEYS if k not in columns)]
    frame = files.read_parquet(path, columns=wanted)
    keys = [
        frame[key].cat.codes.to_numpy()
        if isinstance(frame[key].dtype, pd.CategoricalDtype)
        else frame[key].to_numpy()
        for key in ROW_KEYS
    ]
    if not _in_order(keys):  # a run of one chunk a method is in order: no sort
        frame = frame.take(np.lexsort(keys[::-1])).reset_index(drop=True)  # stable
    return frame if columns is None else frame[columns]


def _in_order(keys: list[np.ndarray]) -> bool:
    """Whether the rows are in lexicographic order of `keys` (each [rows])."""
    tied = None  # pairs of neighbouring rows equal in every key so far
    for key in keys:
        step = np.diff(key.astype(np.int64))
        if np.any((step < 0) if tied is None else (step < 0) & tied):
            return False
        tied = (step == 0) if tied is None else tied & (step == 0)
    return True
