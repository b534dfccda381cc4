"""The interaction log's schema: one typed `Record` per interaction, its columns named once.

`interactions.parquet` holds one row per interaction (paper §III-B, one pass of the loop),
ordered by `step`. The per-(height, action) tables are spread over columns named by
`column` (`lp_h{h}_a{a}`: learning progress as planned on at the step; `p_h{h}_a{a}`:
P(stable) after the step's update); the play loop writes them and the report reads them
through the same names. The event lists (interventions, faults, the injected fault) are JSON
text, each list beside its length.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from jaxcur.core.constants import N_ACTIONS
from jaxcur.io.files import read_parquet
from jaxcur.robot.geometry import MAX_HEIGHT

LOG_NAME = "interactions.parquet"
HEIGHTS = tuple(range(MAX_HEIGHT))  # the heights placed upon: 0 (the floor) .. MAX_HEIGHT - 1
ACTIONS = tuple(range(N_ACTIONS))  # action = number of on-bits of the placement's features
# column prefix -> Record field ("adm": 1.0 where the scene admitted the pair, else 0.0)
TABLES = {"lp": "learning_progress", "p": "p_stable", "adm": "admitted"}
TIMINGS = ("host_ms", "wall_s")  # wall-clock columns: they differ from run to run


def column(prefix: str, height: int, action: int) -> str:
    """The column of one (height, action) entry of a table: `{prefix}_h{height}_a{action}`."""
    return f"{prefix}_h{height}_a{action}"


def columns(prefix: str, heights: Sequence[int] = HEIGHTS) -> list[str]:
    """A table's columns for `heights`, height-major (`prefix` "lp" or "p")."""
    return [column(prefix, h, a) for h in heights for a in ACTIONS]


Table = tuple[tuple[float, ...], ...]  # [height][action]


def as_table(values: Any) -> Table:
    """An (H, N_ACTIONS) array as a nested tuple of Python floats."""
    return tuple(tuple(row) for row in np.asarray(values)[: len(HEIGHTS)].tolist())


@dataclasses.dataclass(frozen=True)
class Record:
    """One interaction, as one row of the log.

    step: the interaction's index. state, action: the (s, a) placed (paper §III-A); rank:
    its index in the value system's ranking. u, v: the placement's pixel; x, y: its table
    point (metres). picked: the block moved; below: the block placed upon (None: the
    floor). prediction: P(stable) predicted before the move (§III-B step 8). stable,
    next_state: the inferred outcome (steps 9-10). learning_progress, p_stable: the
    [height][action] tables (`TABLES`). interventions, faults: the safety monitor's and
    the teacher's interventions, the faults seen and how each was handled; injected: the
    fault the stand-in's injector armed, if any. host_ms, wall_s: host compute and wall time.
    chosen_state, chosen_action: the agent's choice among the admitted pairs, before the
    ranking fell through to another (rank > 0); admitted: 1.0 for every (height, action) the
    scene admitted (`Player._available`), else 0.0. A log written before these columns
    existed reads back -1 and NaN.
    """

    step: int
    state: int
    action: int
    rank: int
    u: float
    v: float
    x: float
    y: float
    picked: str
    below: str | None
    prediction: float
    stable: bool
    next_state: int
    learning_progress: Table
    p_stable: Table
    interventions: list[dict[str, Any]]
    faults: list[dict[str, Any]]
    injected: dict[str, Any] | None
    host_ms: float
    wall_s: float
    chosen_state: int = -1
    chosen_action: int = -1
    admitted: Table = ()

    def to_row(self) -> dict[str, Any]:
        """The record as a log row: column name -> plain value."""
        row: dict[str, Any] = {}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.name in TABLES.values():
                prefix = next(p for p, name in TABLES.items() if name == field.name)
                for h in HEIGHTS:
                    for a in ACTIONS:  # an empty table (not recorded) as NaN
                        row[column(prefix, h, a)] = float(value[h][a]) if value else math.nan
            elif field.name in ("interventions", "faults"):
                row[field.name] = json.dumps(value)
                row[f"n_{field.name}"] = len(value)
            elif field.name == "injected":
                row[field.name] = json.dumps(value)
            else:
                row[field.name] = value
        return row

    @classmethod
    def from_row(cls, row: Mapping[str, Any]) -> Record:
        """The inverse of `to_row`, from a row read back from the log."""
        values: dict[str, Any] = {}
        for field in dataclasses.fields(cls):
            name = field.name
            if name in TABLES.values():
                prefix = next(p for p, table in TABLES.items() if table == name)
                values[name] = tuple(
                    tuple(float(row.get(column(prefix, h, a), math.nan)) for a in ACTIONS)
                    for h in HEIGHTS
                )
            elif name in ("interventions", "faults", "injected"):
                values[name] = json.loads(row[name])
            elif name == "below":
                values[name] = None if _missing(row[name]) else str(row[name])
            elif name not in row:  # a column added later (`chosen_*`): its "unknown"
                values[name] = field.default
            else:
                values[name] = _plain(row[name])
        return cls(**values)


def _missing(value: Any) -> bool:
    """Whether a cell read back from parquet is a null."""
    return value is None or value is pd.NA or (isinstance(value, float) and math.isnan(value))


def _plain(value: Any) -> Any:
    """A NumPy scalar as the Python scalar it holds."""
    return value.item() if isinstance(value, np.generic) else value


def frame(records: Iterable[Record]) -> pd.DataFrame:
    """The log as a table, one row per record (`below` as a nullable string column)."""
    table = pd.DataFrame([record.to_row() for record in records])
    table["below"] = table["below"].astype("string")
    return table


def digest(records: Iterable[Record], before: str = "") -> str:
    """The SHA-256 chain of log rows without their `TIMINGS` ("" for none): each row's JSON
    hashed with the digest of the rows before it, so the loop extends it a row at a time
    (`digest([record], before)`) instead of hashing the whole log at every interaction. The
    same for records as played and as read back from the log (`read_records`), and for a
    resumed run as for the uninterrupted one: what a checkpoint records of the log it was
    written after."""
    value = before
    for record in records:
        row = {k: v for k, v in record.to_row().items() if k not in TIMINGS}
        text = value + json.dumps(row, sort_keys=True, default=_plain)
        value = hashlib.sha256(text.encode()).hexdigest()
    return value


def write(put: Callable[[str, Callable[[Path], Any]], Any], records: Sequence[Record]) -> None:
    """Writes the log through `put(name, write_to_tmp)` (a run's `store.Run.write`)."""
    put(LOG_NAME, lambda tmp: frame(records).to_parquet(tmp, index=False))


def read_log(run_dir: str | Path) -> pd.DataFrame:
    """The interaction log of a run; safe to call while the run is writing it."""
    return read_parquet(Path(run_dir) / LOG_NAME)


def read_records(run_dir: str | Path) -> list[Record]:
    """The log of a run as records, ordered as written (none if there is no log yet)."""
    if not (Path(run_dir) / LOG_NAME).exists():
        return []
    return [Record.from_row(row) for row in read_log(run_dir).to_dict("records")]
