"""Sweeps: one table over many run directories under one root (Hydra multirun) and the
grid points of a vectorized sweep.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from jaxcur.analysis import stats
from jaxcur.analysis.frames import ROW_KEYS, SWEEP_FIXED, SWEEP_VALUES
from jaxcur.config import SWEPT, ExperimentConfig
from jaxcur.core.constants import CURVE_METRICS
from jaxcur.io.files import read_parquet

if TYPE_CHECKING:  # the readers (compare, aggregate) load no JAX; `grid_frame` does
    from jaxcur.engine.experiment import BatchResult

# --- Sweeps: many run directories under one root (Hydra multirun) -----------------------------


def parse_override(text: str) -> tuple[str, Any] | None:
    """('agent.alpha', 0.1) from 'agent.alpha=0.1'; None for Hydra's own keys or a deletion.

    Read by Hydra's own override parser, so a value means what it meant on the command line:
    'null' -> None, '0.1' and '1e-3' -> floats, 'true' -> True, "'1'" (quoted) -> the string
    '1'; a list, a map or a sweep ('1,2', 'interval(0,1)') is kept as the text it was
    written as, a single column value. Text Hydra cannot parse is kept as written too.
    """
    from hydra.errors import HydraException

    try:
        (override,) = _override_parser().parse_overrides([text])
    except HydraException:
        if "=" not in text:
            return None
        key, raw = text.split("=", 1)
        key = key.strip().lstrip("+~")
        return None if not key or key.split(".")[0].split("/")[0] == "hydra" else (key, raw)
    if override.is_delete() or override.is_hydra_override():
        return None
    if not override.is_sweep_override():
        value = override.value()
        if value is None or isinstance(value, (bool, int, float, str)):
            return override.key_or_group, value
    return override.key_or_group, override.input_line.split("=", 1)[1].strip()


@functools.cache
def _override_parser() -> Any:
    """Hydra's override parser (imported on first use: Hydra loads slowly)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    return OverridesParser.create()


def run_overrides(run_dir: Path) -> dict[str, Any]:
    """The run's overrides from meta.json as {key: parsed value}, Hydra's own left out."""
    meta = json.loads((Path(run_dir) / "meta.json").read_text())
    parsed = (parse_override(str(text)) for text in meta.get("overrides") or [])
    return dict(item for item in parsed if item is not None)


def override_label(run_dir: Path) -> str:
    """The run's overrides as given on the command line, space-separated (Hydra's left out)."""
    meta = json.loads((Path(run_dir) / "meta.json").read_text())
    texts = [str(text) for text in meta.get("overrides") or []]
    return " ".join(text for text in texts if parse_override(text) is not None)


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    return "number" if isinstance(value, (int, float)) else type(value).__name__


def run_summary(run_dir: Path) -> pd.DataFrame:
    """One row per (method, seed) of a run: final values and areas under its curves."""
    columns = [*ROW_KEYS, *CURVE_METRICS]
    metrics = read_parquet(Path(run_dir) / "metrics.parquet", columns=columns)
    metrics["method"] = metrics["method"].astype(str)
    metrics = metrics.sort_values(["method", "seed", "step"], kind="stable")
    rows = []
    for (method, seed), frame in metrics.groupby(["method", "seed"], sort=True):
        steps = frame["step"].to_numpy(np.float64)
        row: dict[str, Any] = {"method": str(method), "seed": int(seed)}
        for name in CURVE_METRICS:
            values = frame[name].to_numpy(np.float64)
            row[f"final_{name}"] = values[-1]
            row[f"{name}_auc"] = float(stats.auc(values, steps))
        rows.append(row)
    return pd.DataFrame(rows, columns=["method", "seed", *SWEEP_VALUES])


def sweep_table(root: Path, finished: list[tuple[Path, str]]) -> pd.DataFrame:
    """One row per (run, method, seed) of the finished runs under `root`.

    Columns: run (its path relative to `root`; for a grid point of a vectorized sweep, the
    path then the point, 'sweep/alpha=0.3,gamma=0.9,transition_lr=None'), one per override key,
    sorted (e.g. 'agent.alpha', values parsed by `parse_override`; a vectorized sweep's grid
    point gives 'agent.alpha', 'agent.gamma' and 'agent.transition_lr'; a key that clashes
    with a fixed column, like the base 'seed', becomes 'config.seed'), method, seed,
    final_distance and final_margin_error (at the last step), distance_auc and
    margin_error_auc (trapezoidal area under the seed's curve over steps 1..T). Rows sorted by
    run (in the order given; grid points in grid order), method, seed. Only deterministic
    outputs enter it, so two identical sweeps give equal tables.

    `finished` lists the verified finished runs to read as (directory, kind), kind "fig5"
    (metrics.parquet) or "sweep" (jaxcur-sweep's sweep.parquet).

    Raises:
      ValueError: a finished run's files are missing or unreadable, naming the run.
    """
    root = Path(root)
    frames, keys = [], []
    for run_dir, kind in finished:
        try:
            parts = sweep_points(run_dir) if kind == "sweep" else [("", {}, run_summary(run_dir))]
            base = run_overrides(run_dir)
        except (OSError, ValueError, KeyError, AttributeError) as error:
            raise ValueError(f"cannot read the finished run {run_dir}: {error}") from error
        for label, point, frame in parts:
            overrides = {
                (f"config.{key}" if key in SWEEP_FIXED else key): value
                for key, value in ({**base, **point}).items()
                if not (kind == "sweep" and key.startswith("grid."))
            }
            keys += [key for key in overrides if key not in keys]
            name = run_dir.relative_to(root).as_posix()
            frame.insert(0, "run", f"{name}/{label}" if label else name)
            frames.append((frame, overrides))
    keys = sorted(keys)
    columns = ["run", *keys, *SWEEP_FIXED[1:]]
    if not frames:
        return pd.DataFrame(columns=columns)
    parts = []
    for frame, overrides in frames:
        for key in keys:
            frame[key] = pd.Series(
                [overrides.get(key)] * len(frame), index=frame.index, dtype=object
            )
        parts.append(frame)
    table = pd.concat(parts, ignore_index=True)[columns]
    for key in keys:
        present = [value for value in table[key] if value is not None]
        if len({_kind(value) for value in present}) > 1:  # e.g. 0.1 and 'auto': keep parquet-able
            table[key] = [None if value is None else str(value) for value in table[key]]
        table[key] = table[key].infer_objects()
    table["seed"] = table["seed"].astype(np.int64)
    return table


def sweep_points(run_dir: Path) -> list[tuple[str, dict[str, Any], pd.DataFrame]]:
    """A vectorized sweep's rows, one (label, {'agent.alpha': ...}, rows) per grid point."""
    table = read_parquet(Path(run_dir) / "sweep.parquet")
    table["method"] = table["method"].astype(str)
    points = []
    for values, frame in table.groupby(list(SWEPT), sort=False, dropna=False):
        point = {
            f"agent.{key}": None if value is None or pd.isna(value) else float(value)
            for key, value in zip(SWEPT, values, strict=True)
        }
        label = ",".join(f"{key}={point[f'agent.{key}']}" for key in SWEPT)
        rows = frame.sort_values(["method", "seed"], kind="stable")[
            ["method", "seed", *SWEEP_VALUES]
        ]
        points.append((label, point, rows.reset_index(drop=True)))
    return points


def grid_frame(
    config: ExperimentConfig, method: str, points: list[dict], result: BatchResult
) -> pd.DataFrame:
    """A vectorized sweep's rows (`jaxcur.engine.sweep.run_grid`'s `result`): one per grid
    point and seed, with the swept values, method, seed, the final distance and margin error,
    and the area under each per-seed curve (trapezoid over steps 1..T)."""
    from jaxcur.engine.sweep import grid_agents

    agents = grid_agents(config, points)
    records = result.records
    frame = pd.DataFrame(
        {
            key: [getattr(agent, key) for agent in agents for _ in range(config.seeds)]
            for key in SWEPT
        }
    )
    frame["method"] = method
    frame["seed"] = np.tile(np.arange(config.seeds), len(points)).astype(np.int32)
    values = {}
    for name in CURVE_METRICS:
        curve = getattr(records, name)
        values[f"final_{name}"] = curve[:, -1]
        values[f"{name}_auc"] = stats.trapezoid(curve, axis=1)  # steps 1..T, unit spacing
    for key in SWEEP_VALUES:
        frame[key] = values[key]
    return frame
