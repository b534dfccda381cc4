"""The run browser's table (`jaxcur-runs`): every run under some directories, described by its
resolved configuration, its state in the store and its final metric.

One row per run, and one per grid point of a vectorized sweep (a grid point is a run of the
study: its row carries the point's agent.alpha, agent.gamma and agent.transition_lr). The
configuration is the one the run's marker records (DONE.json, or RUN.json while it runs):
every key, defaults included, spelled as the config spells it (`null`, `[0]`), flattened to
dotted keys (`agent.alpha`); so is the code it ran (`store.code_of`). `differing` says which
keys tell the listed rows apart, `mixed_code` which code versions.
"""

from __future__ import annotations

import datetime
import json
import math
import numbers
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from jaxcur.io import files, store

# running: a live process on this host holds its directory (`store.holder`); unfinished:
# killed or stopped, for the same command to redo or resume
STATUSES = ("finished", "running", "unfinished", "corrupt")
METRICS = ("distance", "margin_error")
# every row's own columns
FIXED = ("run", "kind", "status", "date", "code", "stream", "seeds", "steps")


@dataclass
class RunRow:
    """One run (or grid point): where it is, what it is, and how it ended."""

    run: str  # its directory (for a grid point: the directory, then the point)
    kind: str  # fig5, sweep, play, compare, ... ('?' where the marker cannot be read)
    status: str  # one of STATUSES
    date: str  # when it finished (unfinished: started), local time, to the minute
    code: str  # the commit it ran from (`store.code_label`: 9 digits, '+dirty', 'unknown')
    stream: int | None  # the random stream's version it drew from (SPEC §1)
    config: dict[str, Any]  # the resolved config, flattened: 'agent.alpha' -> 1.0
    # each method's final metric: mean, lo, hi
    final: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    problem: str = ""  # why it is corrupt

    def value(self, key: str) -> Any:
        """The row's value of a column: a fixed one, a config key or 'final.<method>' (its
        mean); KeyError where it has none."""
        if key in FIXED:
            if key in ("seeds", "steps"):
                return self.config.get(key)
            return getattr(self, key)
        if key.startswith("final."):
            return self.final[key.removeprefix("final.")][0]
        return self.config[key]


def flatten(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """{'agent': {'alpha': 1.0}} -> {'agent.alpha': 1.0}; lists stay values."""
    flat: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            flat.update(flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def spell(value: Any) -> str:
    """A value as a config override spells it: null, true, 0.1, 1.0, [random,curiosity], a
    string bare (so `--where` takes what `jaxcur-fig5` takes)."""
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(spell(item) for item in value) + "]"
    if isinstance(value, (bool, numbers.Integral)) or value is None:
        return json.dumps(value if isinstance(value, bool) or value is None else int(value))
    if isinstance(value, numbers.Real):
        # 1.0 and 1e-06, as the config shows them; NaN is how a table holds a null
        return "null" if math.isnan(value) else repr(float(value))
    return json.dumps(value)


def _date(marker: Mapping[str, Any]) -> str:
    stamp = marker.get("finished", marker.get("started"))
    if not isinstance(stamp, (int, float)):
        return ""
    return datetime.datetime.fromtimestamp(stamp).strftime("%Y-%m-%d %H:%M")


def _interval(values: Sequence[float]) -> tuple[float, float, float]:
    """The mean and its 95% normal interval (as every fig5 run's curves.csv)."""
    import numpy as np

    from jaxcur.analysis import stats

    band = stats.normal_interval(np.asarray(values, np.float64))
    return float(band.point), float(band.lo), float(band.hi)


def _fig5_finals(run_dir: Path, metric: str) -> dict[str, tuple[float, float, float]]:
    """Per method, the last step's mean of `metric` with its interval (curves.csv)."""
    import pandas as pd

    curves = pd.read_csv(run_dir / "curves.csv")
    finals: dict[str, tuple[float, float, float]] = {}
    for method, rows in curves.groupby("method", sort=False):
        last = rows.loc[rows["step"].idxmax()]
        mean, lo, hi = (float(last[f"{metric}_{part}"]) for part in ("mean", "lo", "hi"))
        finals[str(method)] = (mean, lo, hi)
    return finals


def _sweep_rows(run_dir: Path, name: str, base: RunRow, metric: str) -> list[RunRow]:
    """A vectorized sweep's grid points, each with its agent values and per-method finals."""
    from jaxcur.analysis import sweep_tables

    config = {key: value for key, value in base.config.items() if not key.startswith("grid.")}
    rows = []
    # (the points' labels spell None as Python does; a row spells it as the config does)
    for _, point, frame in sweep_tables.sweep_points(run_dir):
        finals = {
            str(method): _interval(part[f"final_{metric}"].to_numpy())
            for method, part in frame.groupby("method", sort=False)
        }
        spelled = ",".join(f"{k.removeprefix('agent.')}={spell(v)}" for k, v in point.items())
        rows.append(
            RunRow(
                run=f"{name}/{spelled}" if name else spelled,
                kind="sweep",
                status=base.status,
                date=base.date,
                code=base.code,
                stream=base.stream,
                config={**config, **point},
                final=finals,
            )
        )
    return rows


def collect(dirs: Iterable[Path], metric: str = "distance") -> list[RunRow]:
    """Every run under `dirs` (any depth), finished ones verified against their manifest.

    Raises:
      ValueError: a metric not in METRICS, or a directory that does not exist.
    """
    if metric not in METRICS:
        raise ValueError(f"metric {metric!r} is not allowed: expected one of {list(METRICS)}")
    rows: list[RunRow] = []
    for root in dirs:
        root = Path(root)
        if not root.is_dir():
            raise ValueError(f"{root} does not exist or is not a directory")
        finished, unfinished = store.finished_runs(root)
        found = sorted(  # naturally, as store.finished_runs orders them: 2 before 10
            [(d, "finished") for d in finished] + [(d, "unfinished") for d in unfinished],
            key=lambda found: files.natural_key(found[0]),
        )
        for run_dir, state in found:
            rows.extend(_rows(run_dir, state, metric))
    return rows


def _rows(run_dir: Path, state: str, metric: str) -> list[RunRow]:
    name = run_dir.as_posix()
    try:
        marker = store.verify(run_dir) if state == "finished" else store.read_marker(run_dir)[1]
    except store.CorruptRunError as error:
        try:
            marker = store.read_marker(run_dir)[1] or {}
        except store.CorruptRunError:
            marker = {}
        return [_row(name, marker, "corrupt", problem=str(error))]
    assert marker is not None  # a finished or running directory has its marker
    if state == "unfinished" and store.holder(run_dir) is not None:
        state = "running"
    base = _row(name, marker, state)
    if state != "finished":
        return [base]
    try:
        if base.kind == "sweep":
            return _sweep_rows(run_dir, name, base, metric)
        if base.kind == "fig5":
            base.final = _fig5_finals(run_dir, metric)
    except (OSError, ValueError, KeyError) as error:
        base.status, base.problem = "corrupt", f"{run_dir}: cannot read its results: {error}"
    return [base]


def _row(name: str, marker: Mapping, status: str, problem: str = "") -> RunRow:
    config = marker.get("config")
    return RunRow(
        run=name,
        kind=str(marker.get("kind", "?")),
        status=status,
        date=_date(marker),
        code=store.code_label(store.code_of(marker)),
        stream=stream if isinstance(stream := marker.get("stream"), int) else None,
        config=flatten(config) if isinstance(config, Mapping) else {},
        problem=problem,
    )


def mixed_code(markers: Mapping[str, Mapping[str, Any]]) -> str | None:
    """None where the runs (name -> its marker) all record one code version (commit, dirty
    flag and random stream, `store.code_of`); else what tells them apart: 'runs of different
    code side by side: 1a2b3c4d5, stream 2: a, b; 9f8e7d6c5+dirty, stream 2: c'."""
    versions: dict[str, list[str]] = {}  # each version (as JSON) -> its runs
    for name, marker in markers.items():
        versions.setdefault(json.dumps(store.code_of(marker), sort_keys=True), []).append(name)
    if len(versions) < 2:
        return None
    parts = []
    for version, names in versions.items():
        code = json.loads(version)
        label = "unknown" if code is None else f"{store.code_label(code)}, stream {code['stream']}"
        more = f" (and {len(names) - 5} more)" if len(names) > 5 else ""
        parts.append(f"{label}: {', '.join(names[:5])}{more}")
    return "runs of different code side by side: " + "; ".join(parts)


def differing(rows: Sequence[RunRow]) -> list[str]:
    """The config keys whose value is not the same in every row (a key some rows lack
    counts as differing), in first-seen order."""
    return differing_keys([row.config for row in rows], skip=FIXED)


def differing_keys(configs: Sequence[Mapping[str, Any]], skip: Iterable[str] = ()) -> list[str]:
    """The keys of flattened configs whose value, as the config spells it, is not the same
    in all of them (a key some lack counts as differing), in first-seen order; a key in
    `skip`, or under a section named in it ('chunk', 'robot' for 'robot.arm'), left out."""
    skipped = set(skip)
    keys: list[str] = []
    for config in configs:
        keys += [
            key
            for key in config
            if key not in keys and key not in skipped and key.split(".")[0] not in skipped
        ]
    absent = "\0"  # no spelled value is this
    return [
        key
        for key in keys
        if len({spell(config[key]) if key in config else absent for config in configs}) > 1
    ]


def keys_of(rows: Sequence[RunRow]) -> list[str]:
    """Every column a row can be filtered or sorted by."""
    keys = list(FIXED)
    for row in rows:
        keys += [key for key in row.config if key not in keys]
        keys += [f"final.{method}" for method in row.final if f"final.{method}" not in keys]
    return keys


def where(rows: Sequence[RunRow], conditions: Sequence[str]) -> list[RunRow]:
    """The rows where every `key=value` holds (the value as the config spells it; numbers
    compare as numbers: agent.alpha=1 matches 1.0).

    Raises:
      ValueError: a condition without '=', or a key no row has (naming the keys there are).
    """
    known = keys_of(rows)
    kept = list(rows)
    for condition in conditions:
        key, sep, wanted = condition.partition("=")
        if not sep:
            raise ValueError(f"--where {condition!r} is not allowed: expected KEY=VALUE")
        if key not in known:
            raise ValueError(f"--where {key!r}: no listed run has it; keys: {', '.join(known)}")
        kept = [row for row in kept if _matches(row, key, wanted)]
    return kept


def _matches(row: RunRow, key: str, wanted: str) -> bool:
    try:
        value = row.value(key)
    except KeyError:
        return False
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        try:
            return math.isclose(float(value), float(wanted), rel_tol=1e-12, abs_tol=0.0)
        except ValueError:
            return False
    return spell(value) == wanted


def sort(rows: Sequence[RunRow], keys: Sequence[str]) -> list[RunRow]:
    """The rows sorted by each key in turn ('key:desc': descending); rows without the key
    last.

    Raises:
      ValueError: a key no row has (naming the keys there are).
    """
    known = keys_of(rows)
    ordered = list(rows)
    for raw in reversed(keys):
        key, _, direction = raw.partition(":")
        if direction not in ("", "asc", "desc"):
            raise ValueError(f"--sort {raw!r} is not allowed: expected KEY, KEY:asc or KEY:desc")
        if key not in known:
            raise ValueError(f"--sort {key!r}: no listed run has it; keys: {', '.join(known)}")
        present, absent = [], []
        for row in ordered:
            try:
                present.append((row.value(key), row))
            except KeyError:
                absent.append(row)
        present.sort(key=lambda pair: _order(pair[0]), reverse=direction == "desc")
        ordered = [row for _, row in present] + absent
    return ordered


def _order(value: Any) -> tuple:
    if value is None:
        return (0, 0.0, "")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (1, float(value), "")
    return (2, 0.0, spell(value))


def records(rows: Sequence[RunRow], columns: Sequence[str]) -> list[dict[str, Any]]:
    """The rows as flat records for csv and json: the fixed columns, the `columns` config
    keys, each method's final mean with lo and hi, the problem of a corrupt run."""
    methods: list[str] = []
    for row in rows:
        methods += [method for method in row.final if method not in methods]
    out = []
    for row in rows:
        record: dict[str, Any] = {key: row.value(key) for key in FIXED}
        record.update({key: row.config.get(key) for key in columns})
        for method in methods:
            mean, lo, hi = row.final.get(method, (None, None, None))
            record.update(
                {f"final.{method}": mean, f"final.{method}.lo": lo, f"final.{method}.hi": hi}
            )
        record["problem"] = row.problem
        out.append(record)
    return out


def _cell(value: Any) -> str:
    return "-" if value is None or value == "" else spell(value)


def table(rows: Sequence[RunRow], columns: Sequence[str], metric: str) -> str:
    """The rows as an aligned text table: the fixed columns, the `columns` config keys and
    one column per method, 'mean [lo, hi]' of the final metric."""
    methods: list[str] = []
    for row in rows:
        methods += [method for method in row.final if method not in methods]
    header = [*FIXED, *columns, *(f"final {metric}: {m}" for m in methods)]
    lines = [header]
    for row in rows:
        cells = [_cell(row.value(key)) for key in FIXED]
        cells += [spell(row.config[key]) if key in row.config else "-" for key in columns]
        for method in methods:
            if method in row.final:
                mean, lo, hi = row.final[method]
                cells.append(f"{mean:.4g} [{lo:.4g}, {hi:.4g}]")
            else:
                cells.append("-")
        lines.append(cells)
    widths = [max(len(line[i]) for line in lines) for i in range(len(header))]
    text = [
        "  ".join(cell.ljust(width) for cell, width in zip(line, widths, strict=True)).rstrip()
        for line in lines
    ]
    return "\n".join([text[0], "  ".join("-" * w for w in widths), *text[1:]])
