"""Result tables on disk: per-step metrics, learning curves, and run metadata.

Every file is written atomically (to a temporary name in the same folder, then renamed),
so a crash never leaves a half-written table behind.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import itertools
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import yaml

if TYPE_CHECKING:  # annotations only: this module stays free of JAX, so plots can use it
    from jaxcur.config import ExperimentConfig
    from jaxcur.experiment import BatchResult

CURVE_METRICS = ("distance", "margin_error")
Z_95 = 1.959963984540054  # two-sided 95% normal quantile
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


DONE = "DONE.json"  # the completion marker, written last


def config_text(config: ExperimentConfig) -> str:
    """The config as the YAML a run directory keeps."""
    return yaml.safe_dump(dataclasses.asdict(config), sort_keys=False)


def is_complete(out_dir: Path, config: ExperimentConfig) -> bool:
    """Whether `out_dir` holds a finished run of `config` (so rerunning it can skip it).

    Raises:
      FileExistsError: it holds a finished run of another config, which must not be lost.
    """
    if not (out_dir / DONE).exists():
        return False
    saved = (out_dir / "config.yaml").read_text() if (out_dir / "config.yaml").exists() else ""
    if saved != config_text(config):
        raise FileExistsError(
            f"{out_dir} holds a finished run of another config; choose another output "
            "directory (hydra.run.dir=... or hydra.sweep.dir=...) to keep both"
        )
    return True


def mark_complete(out_dir: Path, info: dict[str, Any]) -> None:
    """Writes the completion marker; call it after every other output is in place."""
    write_json(out_dir / DONE, info)


def metrics_frame(method: str, result: BatchResult) -> pd.DataFrame:
    """One row per (seed, step) of one method, steps counted from 1 (SPEC §3)."""
    seeds, steps = result.records.state.shape
    columns = {
        "method": pd.Categorical([method] * (seeds * steps)),
        "seed": np.repeat(np.arange(seeds, dtype=np.int32), steps),
        "step": np.tile(np.arange(1, steps + 1, dtype=np.int32), seeds),
    }
    for name, values in result.records._asdict().items():
        columns[name] = np.asarray(values).reshape(-1)
    return pd.DataFrame(columns)


def curves_frame(method: str, result: BatchResult) -> pd.DataFrame:
    """Mean over seeds and 95% normal interval of each metric, per step from 0."""
    columns: dict[str, Any] = {"step": np.arange(result.records.state.shape[1] + 1)}
    for i, name in enumerate(CURVE_METRICS):
        values = np.concatenate(
            [result.initial[:, i : i + 1], getattr(result.records, name)], axis=1
        ).astype(np.float64)
        mean = values.mean(axis=0)
        sem = values.std(axis=0, ddof=1) / np.sqrt(len(values)) if len(values) > 1 else 0.0
        columns |= {f"{name}_mean": mean, f"{name}_lo": mean - Z_95 * sem}
        columns[f"{name}_hi"] = mean + Z_95 * sem
    frame = pd.DataFrame(columns)
    frame.insert(0, "method", method)
    frame["n_seeds"] = len(result.initial)
    return frame


def tables_frame(method: str, seed_ids: list[int], result: BatchResult) -> pd.DataFrame:
    """Long table of the traced seeds' LP and P(stable) per (step from 0, height, action).

    P(stable) is NaN at height N, where nothing can be placed.
    """
    progress = np.asarray(result.tables.learning_progress)  # [seeds, steps + 1, N + 1, 6]
    p_stable = np.asarray(result.tables.p_stable)  # [seeds, steps + 1, N, 6]
    p_stable = np.concatenate([p_stable, np.full_like(p_stable[:, :, :1], np.nan)], axis=2)
    seeds, steps, heights, actions = progress.shape
    grid = np.indices((seeds, steps, heights, actions)).reshape(4, -1)
    return pd.DataFrame(
        {
            "method": pd.Categorical([method] * grid.shape[1]),
            "seed": np.asarray(seed_ids, np.int32)[grid[0]],
            "step": grid[1].astype(np.int32),
            "height": grid[2].astype(np.int32),
            "action": grid[3].astype(np.int32),
            "learning_progress": progress.reshape(-1),
            "p_stable": p_stable.reshape(-1),
        }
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


def begin_run(out_dir: Path, config: ExperimentConfig) -> float | None:
    """Starts a run in `out_dir`: writes its config.yaml and returns the start time
    (`time.perf_counter()`), or None if `out_dir` already holds this finished run.

    Raises:
      FileExistsError: it holds a finished run of another config (see `is_complete`).
    """
    if is_complete(out_dir, config):
        return None
    out_dir.mkdir(parents=True, exist_ok=True)
    text = config_text(config)
    write_atomic(out_dir / "config.yaml", lambda tmp: tmp.write_text(text))
    return time.perf_counter()


def finish_run(
    out_dir: Path, config: ExperimentConfig, start: float, /, **extra: Any
) -> dict[str, Any]:
    """Ends a run begun at `start`: writes meta.json (`run_metadata`, then `extra`'s keys),
    then the completion marker. Call it after every other output is in place.

    Returns:
      The metadata written to meta.json.
    """
    meta = run_metadata(config, time.perf_counter() - start) | extra
    write_json(out_dir / "meta.json", meta)
    mark_complete(out_dir, {"wall_time_s": meta["wall_time_s"]})
    return meta


# --- Sweeps: many run directories under one root (Hydra multirun) -----------------------------


SWEEP_VALUES = ("final_distance", "final_margin_error", "distance_auc", "margin_error_auc")
SWEEP_FIXED = ("run", "method", "seed", *SWEEP_VALUES)  # the sweep_table columns besides overrides
trapezoid = getattr(np, "trapezoid", None) or np.trapz  # np.trapezoid is NumPy >= 2.0


def _natural_key(path: Path) -> list[tuple[int, int | str]]:
    """Sorts run directories as 0, 1, 2, ..., 10 rather than 0, 1, 10, 2."""
    key: list[tuple[int, int | str]] = []
    for part in path.parts:
        for digits, piece in itertools.groupby(part, str.isdigit):
            text = "".join(piece)
            key.append((0, int(text)) if digits else (1, text))
        key.append((2, ""))  # ends a part, so "a/b" sorts before "a0"
    return key


def finished_runs(root: Path) -> tuple[list[Path], list[Path]]:
    """The run directories under `root` (any depth, `root` itself included).

    Hidden folders (Hydra's `.hydra`, which holds its own config.yaml) are not searched.

    Returns:
      (finished, unfinished): directories holding the completion marker DONE.json, and
      directories holding config.yaml but no DONE.json; each sorted naturally (2 before 10).
    """
    root = Path(root)
    finished, unfinished = [], []
    for here, dirs, files in os.walk(root):
        dirs[:] = [name for name in dirs if not name.startswith(".")]
        if DONE in files:
            finished.append(Path(here))
        elif "config.yaml" in files:
            unfinished.append(Path(here))
    return sorted(finished, key=_natural_key), sorted(unfinished, key=_natural_key)


def parse_override(text: str) -> tuple[str, Any] | None:
    """('agent.alpha', 0.1) from 'agent.alpha=0.1'; None for Hydra's own keys or a deletion.

    The value is read as YAML ('null' -> None, '0.1' -> 0.1, 'true' -> True), and '1e-3',
    which YAML 1.1 leaves a string, as a float; lists, maps and the like stay strings.
    """
    if "=" not in text:
        return None  # '~key' deletes a key: nothing to tabulate
    key, raw = text.split("=", 1)
    key = key.strip().lstrip("+")
    if not key or key == "hydra" or key.startswith("hydra."):
        return None
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError:
        value = raw
    if isinstance(value, str):
        with contextlib.suppress(ValueError):
            value = float(value)
    if value is not None and not isinstance(value, (bool, int, float, str)):
        value = raw
    return key, value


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
    columns = ["method", "seed", "step", *CURVE_METRICS]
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
            row[f"{name}_auc"] = float(trapezoid(values, steps))
        rows.append(row)
    return pd.DataFrame(rows, columns=["method", "seed", *SWEEP_VALUES])


def sweep_table(root: Path, finished: list[Path] | None = None) -> pd.DataFrame:
    """One row per (run, method, seed) of the finished runs under `root`.

    Columns: run (its path relative to `root`), one per override key, sorted (e.g. 'agent.alpha',
    values parsed by `parse_override`; a key that clashes with a fixed column, like the base
    'seed', becomes 'config.seed'), method, seed, final_distance and final_margin_error (at
    the last step), distance_auc and margin_error_auc (trapezoidal area under the seed's curve
    over steps 1..T). Rows sorted by run (naturally), method, seed. Only deterministic
    outputs enter it, so two identical sweeps give equal tables.

    `finished` is the first list `finished_runs(root)` returns, where the caller has it
    already (default: found here).

    Raises:
      ValueError: a finished run's files are missing or unreadable, naming the run.
    """
    root = Path(root)
    if finished is None:
        finished, _ = finished_runs(root)
    frames, keys = [], []
    for run_dir in finished:
        try:
            overrides = run_overrides(run_dir)
            frame = run_summary(run_dir)
        except (OSError, ValueError, KeyError, AttributeError) as error:
            raise ValueError(f"cannot read the finished run {run_dir}: {error}") from error
        overrides = {
            (f"config.{key}" if key in SWEEP_FIXED else key): value
            for key, value in overrides.items()
        }
        keys += [key for key in overrides if key not in keys]
        frame.insert(0, "run", run_dir.relative_to(root).as_posix())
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
