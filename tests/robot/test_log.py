"""The interaction log's schema: one record, its column names defined once (jaxcur.robot.log)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd

from jaxcur.core.constants import N_ACTIONS
from jaxcur.robot import log
from jaxcur.robot.geometry import MAX_HEIGHT
from jaxcur.robot.log import Record
from jaxcur.robot.reporting.report import trace_frame


def record(step: int, below: str | None = "red") -> Record:
    lp = np.arange(MAX_HEIGHT * N_ACTIONS, dtype=np.float32).reshape(MAX_HEIGHT, N_ACTIONS) / 7
    return Record(
        step=step,
        state=1,
        action=4,
        rank=0,
        u=320.0,
        v=241.0,
        x=0.01,
        y=-0.02,
        picked="blue",
        below=below,
        prediction=0.25,
        stable=True,
        next_state=2,
        learning_progress=log.as_table(lp + step),
        p_stable=log.as_table(np.full((MAX_HEIGHT + 1, N_ACTIONS), 0.5)),  # a 4th row is cut
        interventions=[{"kind": "turn_gripper", "obstacles": ["green"]}],
        faults=[],
        injected=None if step else {"kind": "grasp_slip"},
        host_ms=1.5,
        wall_s=0.25,
        chosen_state=2,
        chosen_action=0,
        admitted=log.as_table(np.eye(MAX_HEIGHT, N_ACTIONS)),
    )


def test_the_per_action_columns_have_one_definition() -> None:
    assert log.column("lp", 2, 5) == "lp_h2_a5"
    assert log.columns("p", (1,)) == [f"p_h1_a{a}" for a in range(N_ACTIONS)]
    assert len(log.columns("lp")) == MAX_HEIGHT * N_ACTIONS
    row = record(0).to_row()
    assert set(log.columns("lp")) | set(log.columns("p")) <= set(row)
    assert row["lp_h1_a2"] == float(np.float32(8 / 7))  # height-major, as written


def test_a_record_survives_the_parquet_round_trip(tmp_path: Path) -> None:
    records = [record(0), record(1, below=None)]
    log.frame(records).to_parquet(tmp_path / log.LOG_NAME, index=False)
    assert log.read_records(tmp_path) == records
    table = log.read_log(tmp_path)
    assert table["below"].dtype == pd.StringDtype() and table["below"].isna().tolist() == [
        False,
        True,
    ]
    assert table["n_interventions"].tolist() == [1, 1] and table["injected"][1] == "null"
    assert list(table.columns[:3]) == ["step", "state", "action"]


def test_a_missing_cell_reads_back_as_none() -> None:
    row = record(3).to_row() | {"below": math.nan}
    assert Record.from_row(row).below is None
    assert Record.from_row(row | {"below": pd.NA}).below is None


def test_the_report_reads_the_columns_the_loop_writes() -> None:
    table = log.frame([record(0), record(1)])
    trace = trace_frame(table, seed=0)
    assert len(trace) == 2 * MAX_HEIGHT * N_ACTIONS
    at = trace[(trace["step"] == 1) & (trace["height"] == 2) & (trace["action"] == 3)]
    assert at["learning_progress"].item() == record(1).learning_progress[2][3]


def test_a_log_from_before_the_choice_columns_reads_back_unknown() -> None:
    """Logs written before `chosen_*` and `adm_*` existed read back -1 and NaN."""
    row = record(3).to_row()
    old = {k: v for k, v in row.items() if not k.startswith(("chosen_", "adm_"))}
    back = Record.from_row(old)
    assert back.chosen_state == -1 and back.chosen_action == -1
    assert np.isnan(np.asarray(back.admitted)).all()
    assert dataclasses.replace(
        back, chosen_state=2, chosen_action=0, admitted=record(3).admitted
    ) == record(3)
