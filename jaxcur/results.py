"""Result tables on disk: per-step metrics, learning curves, and run metadata.

Every file is written atomically (to a temporary name in the same folder, then renamed),
so a crash never leaves a half-written table behind.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import itertools
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import yaml

from jaxcur import stats
from jaxcur.config import CURVE_METRICS, SWEPT

if TYPE_CHECKING:  # annotations only: this module stays free of JAX, so plots can use it
    from jaxcur.config import ExperimentConfig
    from jaxcur.experiment import BatchResult
    from jaxcur.store import Run

ROW_KEYS = ("method", "seed", "step")  # what a row of metrics.parquet or trace.parquet is of
# trace.parquet's values per (method, seed, step, height, action), read by plots.fig7
TRACE_VALUES = ("learning_progress", "p_stable", "reward")
PACKAGES = ("jaxcur", "jax", "jaxlib", "numpy", "pandas", "pyarrow", "matplotlib", "hydra-core")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yields a temporary path beside `path`; renames it onto `path` if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual mode
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_atomic(path: str | os.PathLike, write: Callable[[Path], Any]) -> None:
    """Calls `write(tmp_path)` and renames the result onto `path`."""
    with atomic_path(path) as tmp:
        write(tmp)


def read_parquet(path: str | os.PathLike, columns: list[str] | None = None) -> pd.DataFrame:
    """Reads a parquet file that a running job may be replacing (see `atomic_path`).

    `pandas.read_parquet(path)` looks up the file's size and then opens it; a rename in
    between gives it the old size with the new bytes ("Page was smaller than expected").
    Reading the bytes through one open file keeps them one version.
    """
    with open(path, "rb") as handle:
        return pd.read_parquet(io.BytesIO(handle.read()), columns=columns)


def write_json(path: str | os.PathLike, data: Any) -> None:
    write_atomic(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2, default=str) + "\n"))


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


def git_commit(path: str | os.PathLike | None = None) -> str | None:
    """The commit of the checkout holding `path` (default: this package), '+dirty' if changed."""
    where = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=where,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return commit + ("+dirty" if dirty else "")


def package_versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def run_metadata(config: ExperimentConfig, wall_time_s: float) -> dict[str, Any]:
    """What it takes to know where a result came from."""
    import jax

    return {
        "config": dataclasses.asdict(config),
        "git_commit": git_commit(),
        "packages": package_versions(),
        "jax_backend": jax.default_backend(),
        "devices": [str(device) for device in jax.devices()],
        "command": sys.argv,
        "wall_time_s": wall_time_s,
    }


def finish_run(writer: Run, config: ExperimentConfig, started: float, **extra: Any) -> None:
    """Ends a batch run (fig5, sweep) begun at `started` (`time.perf_counter()`): writes
    config.yaml (the run's identity config), meta.json (`run_metadata`, then `extra`'s keys)
    and, last, the store's DONE.json. Call it after every other output is in place."""
    writer.write_text("config.yaml", yaml.safe_dump(writer.identity["config"], sort_keys=False))
    wall_time_s = time.perf_counter() - started
    writer.write_json("meta.json", run_metadata(config, wall_time_s) | extra)
    writer.finish(wall_time_s=wall_time_s)


# --- Sweeps: many run directories under one root (Hydra multirun) -----------------------------


# a seed's summary of each curve metric: its value at the last step, its area over steps 1..T
# ("final_distance", "final_margin_error", "distance_auc", "margin_error_auc")
SWEEP_VALUES = (
    *(f"final_{name}" for name in CURVE_METRICS),
    *(f"{name}_auc" for name in CURVE_METRICS),
)
SWEEP_FIXED = ("run", "method", "seed", *SWEEP_VALUES)  # the sweep_table columns besides overrides


def natural_key(path: Path) -> list[tuple[int, int | str]]:
    """Sorts run directories as 0, 1, 2, ..., 10 rather than 0, 1, 10, 2."""
    key: list[tuple[int, int | str]] = []
    for part in path.parts:
        for digits, piece in itertools.groupby(part, str.isdigit):
            text = "".join(piece)
            key.append((0, int(text)) if digits else (1, text))
        key.append((2, ""))  # ends a part, so "a/b" sorts before "a0"
    return key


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
