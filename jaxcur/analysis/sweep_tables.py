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
from jaxcur.analysis.frames import COMPARABLE, ROW_KEYS, SWEEP_FIXED, SWEEP_VALUES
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


def resolved_config(run_dir: Path) -> dict[str, Any]:
    """The run's whole resolved config from its marker (DONE.json), flattened to dotted keys:
    defaults included, as the run used them ({} where the marker has none)."""
    from jaxcur.analysis.runs import flatten
    from jaxcur.io import store

    _, marker = store.read_marker(Path(run_dir))
    config = (marker or {}).get("config")
    return flatten(config) if isinstance(config, dict) else {}


def sweep_table(root: Path, finished: list[tuple[Path, str]]) -> pd.DataFrame:
    """One row per (run, method, seed) of the finished runs under `root`.

    Columns: run (its path relative to `root`; for a grid point of a vectorized sweep, the
    path then the point, 'sweep/alpha=0.3,gamma=0.9,transition_lr=null'), one per config key
    that was overridden in some run or differs between the runs, sorted (e.g. 'agent.alpha';
    a key that clashes with a fixed column, like the base 'seed', becomes 'config.seed'),
    method, seed, final_distance and final_margin_error (at the last step), distance_auc and
    margin_error_auc (trapezoidal area under the seed's curve over steps 1..T). A key's value
    is the run's resolved one (DONE.json's config: a run that did not override agent.alpha
    has its default, 1.0, and agent.transition_lr=None is the config's null, 1/n); a key the
    config does not have (a Hydra group) is the override's value as parsed by
    `parse_override`; a grid point's agent.alpha, agent.gamma and agent.transition_lr are
    the point's. A list is written as an override spells it ('[random,curiosity]'). Rows
    sorted by run (in the order given; grid points in grid order), method, seed. Only
    deterministic outputs enter it, so two identical sweeps give equal tables.

    `finished` lists the verified finished runs to read as (directory, kind), kind "fig5"
    (metrics.parquet) or "sweep" (jaxcur-sweep's sweep.parquet).

    Raises:
      ValueError: a finished run's files are missing or unreadable, naming the run.
    """
    from jaxcur.analysis.runs import spell

    root = Path(root)
    frames, keys = [], []
    for run_dir, kind in finished:
        try:
            parts = sweep_points(run_dir) if kind == "sweep" else [("", {}, run_summary(run_dir))]
            base = run_overrides(run_dir)
            resolved = resolved_config(run_dir)
        except (OSError, ValueError, KeyError, AttributeError) as error:
            raise ValueError(f"cannot read the finished run {run_dir}: {error}") from error
        for label, point, frame in parts:
            config = {k: v for k, v in resolved.items() if not k.startswith("grid.")}
            config.update(point)
            values = {key: config.get(key, value) for key, value in {**base, **point}.items()}
            values = {
                key: value
                for key, value in values.items()
                if not (kind == "sweep" and key.startswith("grid."))
            }
            keys += [key for key in values if key not in keys]
            name = run_dir.relative_to(root).as_posix()
            frame.insert(0, "run", f"{name}/{label}" if label else name)
            frames.append((frame, values, config))
    # and every resolved key whose value is not the same in all runs
    absent = object()
    for key in dict.fromkeys(k for _, _, config in frames for k in config):
        spelled = {spell(c[key]) if key in c else absent for _, _, c in frames}
        if len(spelled) > 1 and key not in keys:
            keys.append(key)
    column = {key: f"config.{key}" if key in SWEEP_FIXED else key for key in keys}
    keys = sorted(keys, key=lambda key: column[key])
    columns = ["run", *(column[key] for key in keys), *SWEEP_FIXED[1:]]
    if not frames:
        return pd.DataFrame(columns=columns)
    parts = []
    for frame, values, config in frames:
        for key in keys:
            value = values[key] if key in values else config.get(key)
            if isinstance(value, (list, tuple)):
                value = spell(value)
            frame[column[key]] = pd.Series([value] * len(frame), index=frame.index, dtype=object)
        parts.append(frame)
    table = pd.concat(parts, ignore_index=True)[columns]
    for key in (column[key] for key in keys):
        present = [value for value in table[key] if value is not None]
        if len({_kind(value) for value in present}) > 1:  # e.g. 0.1 and 'auto': keep parquet-able
            table[key] = [None if value is None else str(value) for value in table[key]]
        table[key] = table[key].infer_objects()
    table["seed"] = table["seed"].astype(np.int64)
    return table


def sweep_points(run_dir: Path) -> list[tuple[str, dict[str, Any], pd.DataFrame]]:
    """A vectorized sweep's rows, one (label, {'agent.alpha': ...}, rows) per grid point."""
    from jaxcur.analysis.runs import spell

    table = read_parquet(Path(run_dir) / "sweep.parquet")
    table["method"] = table["method"].astype(str)
    points = []
    for values, frame in table.groupby(list(SWEPT), sort=False, dropna=False):
        point = {
            f"agent.{key}": None if value is None or pd.isna(value) else float(value)
            for key, value in zip(SWEPT, values, strict=True)
        }
        label = ",".join(f"{key}={spell(point[f'agent.{key}'])}" for key in SWEPT)
        rows = frame.sort_values(["method", "seed"], kind="stable")[
            ["method", "seed", *SWEEP_VALUES]
        ]
        points.append((label, point, rows.reset_index(drop=True)))
    return points


class GridTables:
    """A vectorized sweep's table and curves for one method, built a chunk of steps at a
    time from `jaxcur.engine.sweep.stream_grid`'s pieces (call it with each), so memory
    holds one chunk's records and the curves, whatever the steps.

    `frame()`: one row per grid point and seed, with the swept values, method, seed, the
    final distance and margin error, and the area under each per-seed curve (trapezoid over
    steps 1..T, unit spacing, in float64: each chunk's area from the step before it).
    `curves()`: `frames.curves_frame` (mean over seeds and 95% normal interval per step, from
    step 0) of every grid point, with the point's alpha, gamma and transition_lr first (a
    null transition_lr is None: the config's 1/n).
    """

    def __init__(self, config: ExperimentConfig, method: str, points: list[dict]) -> None:
        from jaxcur.engine.sweep import grid_agents

        self.config, self.method = config, method
        self.agents = grid_agents(config, points)
        self.last: dict[str, np.ndarray] = {}  # each metric's previous step, per row
        self.final: dict[str, np.ndarray] = {}
        self.area = {name: np.zeros(len(points) * config.seeds) for name in CURVE_METRICS}
        self.parts: list[list[pd.DataFrame]] = [[] for _ in points]  # each point's curves

    def __call__(self, piece: BatchResult) -> None:
        from jaxcur.analysis.frames import curves_frame

        for name in CURVE_METRICS:
            curve = np.asarray(getattr(piece.records, name))
            self.final[name] = curve[:, -1]  # in the run's dtype, as the records hold it
            curve = curve.astype(np.float64)
            if name in self.last:  # the area between this chunk and the one before
                curve = np.concatenate([self.last[name][:, None], curve], axis=1)
            self.area[name] += stats.trapezoid(curve, axis=1)
            self.last[name] = curve[:, -1]
        n = self.config.seeds
        for g, part in enumerate(self.parts):
            rows = slice(g * n, (g + 1) * n)
            point = piece._replace(
                initial=piece.initial[rows],
                records=type(piece.records)(*(field[rows] for field in piece.records)),
                tables=None,
                traced=(),
            )
            part.append(curves_frame(self.method, point))

    def frame(self) -> pd.DataFrame:
        n = self.config.seeds
        # floats and None as objects: a null (transition_lr's 1/n) is a null in the parquet
        # file (and None in the frame), not NaN
        values_of = {key: [getattr(agent, key) for agent in self.agents] for key in SWEPT}
        frame = pd.DataFrame(
            {
                key: pd.Series(np.repeat(values, n).tolist(), dtype=object)
                for key, values in values_of.items()
            }
        )
        frame["method"] = self.method
        frame["seed"] = np.tile(np.arange(n), len(self.agents)).astype(np.int32)
        values = {}
        for name in CURVE_METRICS:
            values[f"final_{name}"] = self.final[name]
            values[f"{name}_auc"] = self.area[name]
        for key in SWEEP_VALUES:
            frame[key] = values[key]
        return frame

    def curves(self) -> pd.DataFrame:
        frames = []
        for agent, part in zip(self.agents, self.parts, strict=True):
            frame = pd.concat(part, ignore_index=True)
            for i, key in enumerate(SWEPT):
                frame.insert(i, key, pd.Series([getattr(agent, key)] * len(frame), dtype=object))
            frames.append(frame)
        return pd.concat(frames, ignore_index=True)


def grid_frame(
    config: ExperimentConfig, method: str, points: list[dict], result: BatchResult
) -> pd.DataFrame:
    """`GridTables.frame` of a whole sweep held in memory (`jaxcur.engine.sweep.run_grid`)."""
    tables = GridTables(config, method, points)
    tables(result)
    return tables.frame()


def grid_curves(
    config: ExperimentConfig, method: str, points: list[dict], result: BatchResult
) -> pd.DataFrame:
    """`GridTables.curves` of a whole sweep held in memory (`run_grid`)."""
    tables = GridTables(config, method, points)
    tables(result)
    return tables.curves()


# --- A study's answer: comparable groups, and the best configuration in each ------------------


def comparable_groups(table: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    """The table's rows split by the COMPARABLE keys it has columns for (world, steps, seeds,
    dtype: runs that differ in one measure different things), as (label, rows) in order of
    first appearance; the label spells the keys' values ('' when all rows are one group)."""
    from jaxcur.analysis.runs import spell

    keys = [key for key in COMPARABLE if key in table.columns]
    spelled = table[keys].apply(lambda column: column.map(spell)) if keys else None
    if spelled is None or all(spelled[key].nunique() <= 1 for key in keys):
        return [("", table)]
    varying = [key for key in keys if spelled[key].nunique() > 1]
    labels = spelled[varying].apply(lambda row: ",".join(f"{k}={row[k]}" for k in varying), axis=1)
    return [(str(label), table[labels == label]) for label in pd.unique(labels)]


def summary(
    table: pd.DataFrame, keys: list[str], value: str = "final_distance", **kw: Any
) -> pd.DataFrame:
    """Per method, every configuration (a combination of the swept `keys`' values; none: a
    run) ranked by the mean of `value` over seeds (lowest first), with its 95% bootstrap
    interval, and the difference to the best (this − best, paired where both have the same
    seeds, and so the same true models, unpaired otherwise) with its interval. A seed that
    two runs of one configuration both ran counts once.

    Returns:
      Columns method, rank, *keys (or run), n_seeds, mean, lo, hi, vs_best, vs_best_lo,
      vs_best_hi, paired.
    """
    from jaxcur.analysis.runs import spell

    by = keys or ["run"]
    rows = []
    for method in pd.unique(table["method"].astype(str)):
        part = table[table["method"].astype(str) == method]
        configs = []
        for _, frame in part.groupby([part[k].map(spell) for k in by], sort=False):
            # a seed counts once: two runs of one configuration (a fig5 job and a grid point
            # of the same values, or one run twice) run the same seed identically
            frame = frame.sort_values("seed", kind="stable").drop_duplicates("seed")
            values = frame[value].to_numpy(np.float64)
            interval = stats.bootstrap([values], stats.mean, **kw)
            configs.append((float(interval.point), frame, interval))
        configs.sort(key=lambda c: c[0])
        best = configs[0]
        for rank, (mean, frame, interval) in enumerate(configs, start=1):
            row: dict[str, Any] = {"method": method, "rank": rank}
            row.update({k: frame[k].iloc[0] for k in by})
            row.update(n_seeds=len(frame), mean=mean, lo=float(interval.lo), hi=float(interval.hi))
            if rank == 1:
                row.update(vs_best=0.0, vs_best_lo=0.0, vs_best_hi=0.0, paired=None)
            else:
                paired = np.array_equal(frame["seed"].to_numpy(), best[1]["seed"].to_numpy())
                diff = stats.difference(
                    frame[value].to_numpy(np.float64),
                    best[1][value].to_numpy(np.float64),
                    paired=paired,
                    **kw,
                )
                row.update(
                    vs_best=float(diff.point),
                    vs_best_lo=float(diff.lo),
                    vs_best_hi=float(diff.hi),
                    paired=paired,
                )
            rows.append(row)
    return pd.DataFrame(rows)


def config_name(row: pd.Series, keys: list[str]) -> str:
    """A row's configuration by its keys' values, as overrides spell them
    ('agent.alpha=0.1 agent.gamma=0.5')."""
    from jaxcur.analysis.runs import spell

    return " ".join(f"{key}={spell(row[key])}" for key in keys)


def summary_lines(frame: pd.DataFrame, keys: list[str], value: str) -> list[str]:
    """Each method's best configuration, named by its parameters, with its interval, and the
    runner-up with its difference to the best."""
    by = keys or ["run"]
    lines = []
    for method, rows in frame.groupby("method", sort=False):
        rows = rows.sort_values("rank")
        best = rows.iloc[0]
        text = (
            f"{method}: best {config_name(best, by)}: {value} {best['mean']:.4g} "
            f"[{best['lo']:.4g}, {best['hi']:.4g}] ({best['n_seeds']} seeds)"
        )
        if len(rows) > 1:
            second = rows.iloc[1]
            resolved = second["vs_best_lo"] > 0
            text += (
                f"; runner-up {config_name(second, by)}: {second['mean']:.4g}, runner-up − best "
                f"{second['vs_best']:.4g} [{second['vs_best_lo']:.4g}, {second['vs_best_hi']:.4g}]"
                f" ({'paired' if second['paired'] else 'unpaired'}"
                f"{'' if resolved else ', not resolved: the interval holds 0'})"
            )
        lines.append(text)
    return lines
