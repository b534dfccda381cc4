"""jaxcur-runs, the run browser: every run of a study (a Hydra multirun of fig5, a vectorized
sweep's grid points) in one table, described by its resolved config, its state in the store
and its final metric."""

from __future__ import annotations

import csv
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jaxcur.analysis import runs, stats
from jaxcur.apps import runs as app
from jaxcur.core.constants import STREAM
from jaxcur.io import store
from tests import entry

TINY = ("seeds=3", "steps=20", "world.n_blocks=3", "chunk=10", "progress=false")  # test_trust's
GRID = ("grid.alpha=[0.3,1]", "grid.gamma=[0.9]", "grid.transition_lr=[null]")
SWEEP = ("seeds=4", "steps=20", "methods=[curiosity]", "progress=false")  # test_trust's


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A study: a fig5 multirun over agent.alpha (jobs 0 and 1) and a vectorized sweep."""
    root = tmp_path_factory.mktemp("study")
    done = entry.run("fig5", "-m", "agent.alpha=0.5,1", *TINY, f"hydra.sweep.dir={root / 'multi'}")
    assert done.returncode == 0, done.stderr
    done = entry.run("sweep", *GRID, *SWEEP, f"hydra.run.dir={root / 'sweep'}")
    assert done.returncode == 0, done.stderr
    return root


def browse(capsys: pytest.CaptureFixture, *args: str | Path) -> tuple[int, str, str]:
    code = app.main([str(arg) for arg in args])
    out, err = capsys.readouterr()
    return code, out, err


def as_records(capsys: pytest.CaptureFixture, *args: str | Path) -> list[dict]:
    code, out, err = browse(capsys, *args, "--format", "json")
    assert code == 0, err
    return json.loads(out)


def test_every_run_and_grid_point_has_its_resolved_config_and_final(study, capsys) -> None:
    records = {Path(r["run"]).relative_to(study).as_posix(): r for r in as_records(capsys, study)}
    assert sorted(records) == [
        "multi/0",
        "multi/1",
        "sweep/alpha=0.3,gamma=0.9,transition_lr=null",
        "sweep/alpha=1.0,gamma=0.9,transition_lr=null",
    ]
    rows = {row.run: row for row in runs.collect([study])}
    job = rows[str(study / "multi/0")]
    # defaults included, as the config has them: never overridden, still there
    assert job.config["agent.alpha"] == 0.5 and job.config["agent.gamma"] == 0.9
    assert job.config["agent.transition_lr"] is None and job.config["world.max_height"] is None
    assert (job.kind, job.status, job.config["seeds"], job.config["steps"]) == (
        "fig5",
        "finished",
        3,
        20,
    )
    # the final metric: the last step's mean over seeds with its normal interval
    metrics = pd.read_parquet(study / "multi/0/metrics.parquet")
    for method in ("random", "optimistic", "curiosity"):
        last = metrics[(metrics["method"] == method) & (metrics["step"] == 20)]["distance"]
        band = stats.normal_interval(last.to_numpy(np.float64))
        np.testing.assert_allclose(job.final[method], [band.point, band.lo, band.hi], rtol=1e-9)
    point = rows[str(study / "sweep/alpha=0.3,gamma=0.9,transition_lr=null")]
    assert point.kind == "sweep" and point.config["agent.alpha"] == 0.3
    assert not any(key.startswith("grid.") for key in point.config)
    table = pd.read_parquet(study / "sweep/sweep.parquet")
    finals = table[np.isclose(table["alpha"], 0.3)]["final_distance"].to_numpy(np.float64)
    band = stats.normal_interval(finals)
    np.testing.assert_allclose(point.final["curiosity"], [band.point, band.lo, band.hi])
    assert set(point.final) == {"curiosity"}


def test_the_table_shows_the_keys_that_differ(study, capsys) -> None:
    code, out, _ = browse(capsys, study / "multi")
    assert code == 0
    header = out.splitlines()[0].split()
    assert "agent.alpha" in header and "agent.gamma" not in header  # only alpha differs
    assert "final distance: curiosity" in out.splitlines()[0]
    assert out.splitlines()[-1] == "2 row(s): 2 finished"
    both = set(runs.differing(runs.collect([study])))
    assert {"agent.alpha", "methods", "trace_seeds"} <= both  # the multirun vs the sweep
    assert "agent.gamma" not in both and "seeds" not in both  # seeds is a fixed column
    code, out, _ = browse(capsys, study / "multi", "--all-keys")
    assert "agent.gamma" in out.splitlines()[0] and "world.max_height" in out.splitlines()[0]


def test_where_filters_on_what_the_config_spells(study, capsys) -> None:
    def names(*conditions: str) -> list[str]:
        records = as_records(capsys, study, "--where", *conditions)
        return sorted(Path(r["run"]).relative_to(study).as_posix() for r in records)

    assert names("agent.alpha=1") == ["multi/1", "sweep/alpha=1.0,gamma=0.9,transition_lr=null"]
    assert names("agent.alpha=1.0", "kind=fig5") == ["multi/1"]
    assert names("agent.transition_lr=null", "methods=[curiosity]") == [
        "sweep/alpha=0.3,gamma=0.9,transition_lr=null",
        "sweep/alpha=1.0,gamma=0.9,transition_lr=null",
    ]
    code, _, err = browse(capsys, study, "--where", "agent.gama=1")
    assert code == 2 and "'agent.gama'" in err and "agent.gamma" in err
    code, _, err = browse(capsys, study, "--where", "agent.alpha")
    assert code == 2 and "expected KEY=VALUE" in err
    code, _, err = browse(capsys, study, "--where", "agent.alpha=7")
    assert code == 2 and "no run under" in err


def test_sort_orders_by_any_column_rows_without_it_last(study, capsys) -> None:
    records = as_records(capsys, study, "--sort", "final.curiosity:desc")
    values = [r["final.curiosity"] for r in records]
    assert values == sorted(values, reverse=True)
    records = as_records(capsys, study, "--sort", "final.random")
    assert [r["kind"] for r in records] == ["fig5", "fig5", "sweep", "sweep"]  # no random: last
    assert records[0]["final.random"] <= records[1]["final.random"]
    code, _, err = browse(capsys, study, "--sort", "final.curiosity:up")
    assert code == 2 and "KEY:desc" in err


def test_csv_and_json_carry_the_same_rows(study, capsys) -> None:
    records = as_records(capsys, study)
    code, out, _ = browse(capsys, study, "--format", "csv")
    assert code == 0
    rows = list(csv.DictReader(io.StringIO(out)))
    assert [r["run"] for r in rows] == [r["run"] for r in records]
    for row, record in zip(rows, records, strict=True):
        assert float(row["final.curiosity"]) == pytest.approx(record["final.curiosity"], rel=1e-12)
        if record["final.random"] is None:  # the sweep ran curiosity only
            assert row["final.random"] == ""
        else:
            assert float(row["final.random"]) == pytest.approx(record["final.random"], rel=1e-12)


def test_a_changed_file_is_corrupt_a_live_run_running_a_killed_one_unfinished(
    study, tmp_path, capsys
) -> None:
    shutil.copytree(study / "multi", tmp_path / "multi")
    (tmp_path / "multi/1/curves.csv").write_text("changed\n")
    writer = store.begin(tmp_path / "running", store.identity("fig5", {"seeds": 5, "steps": 9}))
    assert writer is not None
    code, out, _ = browse(capsys, tmp_path)
    assert code == 0
    lines = {line.split()[0]: line for line in out.splitlines()[2:] if line.startswith("/")}
    assert lines[str(tmp_path / "multi/1")].split()[2] == "corrupt"
    assert lines[str(tmp_path / "running")].split()[2] == "running"  # its writer is alive
    assert f"corrupt: {tmp_path / 'multi/1/curves.csv'} does not match its size" in out
    assert out.splitlines()[-1] == "3 row(s): 1 finished, 1 running, 1 corrupt"
    writer.close()  # as the kill of its process would
    code, out, _ = browse(capsys, tmp_path)
    assert out.splitlines()[-1] == "3 row(s): 1 finished, 1 unfinished, 1 corrupt"


def test_a_missing_directory_is_exit_2(tmp_path, capsys) -> None:
    code, _, err = browse(capsys, tmp_path / "nowhere")
    assert code == 2 and "nowhere does not exist" in err


def test_values_are_spelled_as_overrides() -> None:
    assert [runs.spell(v) for v in (None, True, 1.0, 1e-6, 3, "observed", ["a", "b"], [0])] == [
        "null",
        "true",
        "1.0",
        "1e-06",
        "3",
        "observed",
        "[a,b]",
        "[0]",
    ]
    assert runs.flatten({"agent": {"alpha": 1.0}, "plugins": [], "grid": {}}) == {
        "agent.alpha": 1.0,
        "plugins": [],
        "grid": {},
    }


def test_runs_are_listed_in_natural_order(tmp_path, capsys) -> None:
    """Job 2 before job 10, as Hydra numbers a multirun's jobs (and finished before or
    after unfinished only by their names)."""
    for name in ("10", "2", "1"):
        writer = store.begin(tmp_path / name, store.identity("bench", {"seeds": 1, "steps": 1}))
        assert writer is not None
        if name != "2":
            writer.finish()
    records = as_records(capsys, tmp_path)
    assert [Path(r["run"]).name for r in records] == ["1", "2", "10"]
    assert [r["status"] for r in records] == ["finished", "unfinished", "finished"]


def test_each_run_shows_the_code_it_ran(study, tmp_path, capsys) -> None:
    here = store.code_label(store.code_version())
    records = as_records(capsys, study)
    assert {(r["code"], r["stream"]) for r in records} == {(here, STREAM)}
    shutil.copytree(study / "multi/0", tmp_path / "0")
    marker = json.loads((tmp_path / "0" / store.DONE).read_text())
    del marker["code"]  # a run from before markers recorded its code
    (tmp_path / "0" / store.DONE).write_text(json.dumps(marker))
    shutil.copytree(study / "multi/1", tmp_path / "1")
    [old, new] = as_records(capsys, tmp_path)
    assert (old["code"], old["stream"], new["code"]) == ("unknown", STREAM, here)
    code, out, _ = browse(capsys, tmp_path)
    assert code == 0 and out.splitlines()[0].split()[4:6] == ["code", "stream"]
    assert out.splitlines()[2].split()[5:7] == ["unknown", str(STREAM)]
    assert runs.mixed_code({"old": marker, "new": store.verify(tmp_path / "1")}) == (
        f"runs of different code side by side: unknown: old; {here}, stream {STREAM}: new"
    )
    assert runs.mixed_code({"a": store.verify(tmp_path / "1"), "b": {}, "c": {}}) is not None
    assert runs.mixed_code({"b": {}, "c": {}}) is None  # one version (unknown)
