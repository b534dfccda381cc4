"""The Fig. 5 entry point end to end, and the figure's matplotlib objects."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from jaxcur.analysis import frames, plots
from jaxcur.config import ExperimentConfig
from jaxcur.core.params import WorldConfig
from jaxcur.engine.experiment import run_batch
from jaxcur.io import store
from tests import entry

ROOT = Path(__file__).resolve().parents[2]
METRIC_COLUMNS = [
    "method",
    "seed",
    "step",
    "state",
    "action",
    "outcome",
    "next_state",
    "distance",
    "margin_error",
]


def written(root: Path) -> list[Path]:
    """The files under `root` (Hydra makes the run directory, empty, before the job)."""
    return [path for path in root.rglob("*") if path.is_file()]


def fig5(*overrides: str) -> entry.Done:
    """jaxcur-fig5 in this process (`tests.entry`)."""
    return entry.run("fig5", "progress=false", *overrides, env={"HYDRA_FULL_ERROR": "1"})


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fig5")
    done = fig5(
        "seeds=3", "steps=20", "world.n_blocks=3", "agent.gamma=0.8", f"hydra.run.dir={out}"
    )
    assert done.returncode == 0, done.stderr
    return out


def test_writes_every_output(run_dir: Path) -> None:
    for name in (
        "metrics.parquet",
        "curves.csv",
        "fig5.png",
        "config.yaml",
        "meta.json",
        "trace.parquet",
    ):
        assert (run_dir / name).stat().st_size > 0, name
    assert not list(run_dir.glob(".*.tmp")), "no temporary files are left behind"


def test_metrics_table(run_dir: Path) -> None:
    metrics = pd.read_parquet(run_dir / "metrics.parquet")
    assert list(metrics.columns) == METRIC_COLUMNS
    assert len(metrics) == 3 * 3 * 20
    assert list(metrics["method"].cat.categories) == ["random", "optimistic", "curiosity"]
    assert (
        metrics.groupby(["method", "seed"], observed=True)["step"]
        .apply(list)
        .map(lambda steps: steps == list(range(1, 21)))
        .all()
    )
    assert metrics["state"].between(0, 3).all()
    assert set(metrics["outcome"].unique()) <= {-1, 1}
    assert np.isfinite(metrics["distance"]).all()


def test_curves_summarise_the_metrics(run_dir: Path) -> None:
    metrics = pd.read_parquet(run_dir / "metrics.parquet")
    curves = pd.read_csv(run_dir / "curves.csv")
    assert curves.groupby("method")["step"].agg(["min", "max"]).values.tolist() == [[0, 20]] * 3
    last = metrics[metrics["step"] == 20].groupby("method", observed=True)["distance"].mean()
    at_20 = curves[curves["step"] == 20].set_index("method")["distance_mean"]
    np.testing.assert_allclose(at_20[last.index], last.values, rtol=1e-6)
    assert (curves["distance_lo"] <= curves["distance_mean"]).all()
    assert (curves["distance_mean"] <= curves["distance_hi"]).all()
    assert (curves["n_seeds"] == 3).all()


def test_metadata_records_provenance(run_dir: Path) -> None:
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["config"]["world"]["n_blocks"] == 3
    assert meta["config"]["agent"]["gamma"] == 0.8
    assert meta["packages"]["jax"] and meta["jax_backend"] == "cpu"
    assert meta["wall_time_s"] > 0
    assert "git_commit" in meta
    assert meta["overrides"][-4:] == ["seeds=3", "steps=20", "world.n_blocks=3", "agent.gamma=0.8"]
    assert not (run_dir / ".hydra").exists()  # Hydra's records stay out of the run directory


def test_the_manifest_lists_every_output_with_its_checksum(run_dir: Path) -> None:
    done = store.verify(run_dir)
    files = sorted(p.name for p in run_dir.iterdir() if p.name != store.DONE)
    assert sorted(done["files"]) == files
    assert done["kind"] == "fig5" and done["config"]["agent"]["gamma"] == 0.8


def test_figure_has_its_series_and_labels(run_dir: Path) -> None:
    figure = plots.fig5(pd.read_csv(run_dir / "curves.csv"))
    distance_ax, margin_ax, distance_log, margin_log = figure.axes
    for ax in (distance_ax, margin_ax):
        assert ax.get_xlabel() == "step" and ax.get_xscale() == "linear"
        assert len(ax.get_lines()) == 3
        assert len(ax.collections) == 3  # one interval band per method
        np.testing.assert_array_equal(ax.get_lines()[0].get_xdata(), np.arange(21))
    for ax in (distance_log, margin_log):  # the early steps: the same curves, from step 1
        assert ax.get_xlabel() == "step (log)" and ax.get_xscale() == "log"
        assert len(ax.get_lines()) == 3 and len(ax.collections) == 3
        np.testing.assert_array_equal(ax.get_lines()[0].get_xdata(), np.arange(1, 21))
    assert "Fig. 5" in distance_ax.get_title() and "early steps" in distance_log.get_title()
    labels = [text.get_text() for text in distance_ax.get_legend().get_texts()]
    assert labels == [plots.METHOD_STYLE[m]["label"] for m in ("random", "optimistic", "curiosity")]
    assert "3 seeds" in distance_ax.get_legend().get_title().get_text()


@pytest.mark.parametrize(
    ("override", "named"),
    [("agent.gamma=1.0", "agent.gamma=1.0"), ("methods=[curiosity,greedy]", "methods='greedy'")],
)
def test_bad_override_stops_before_any_work(tmp_path: Path, override: str, named: str) -> None:
    done = fig5(override, f"hydra.run.dir={tmp_path}")
    assert done.returncode == 2
    assert named in done.stdout + done.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("override", "named"),
    [("seeds=abc", "full_key: seeds"), ("agent.alhpa=1", "Key 'alhpa' not in 'AgentConfig'")],
)
def test_wrong_type_or_unknown_key_is_rejected_at_compose(
    tmp_path: Path, override: str, named: str
) -> None:
    done = fig5(override, f"hydra.run.dir={tmp_path}")
    assert done.returncode == 1
    assert named in done.stdout + done.stderr
    assert list(tmp_path.iterdir()) == []


def test_tables_are_written_a_chunk_at_a_time_and_read_back_as_one_table(
    tmp_path: Path,
) -> None:
    """3 chunks of 20 steps (the module run's program): each method's chunks are row groups of
    metrics.parquet and trace.parquet, and the tables read back (`frames.read_table`) equal
    those built from the whole run in memory; curves.csv is byte for byte the same."""
    done = fig5("seeds=3", "steps=60", "chunk=20", "world.n_blocks=3", f"hydra.run.dir={tmp_path}")
    assert done.returncode == 0, done.stderr
    config = ExperimentConfig(world=WorldConfig(n_blocks=3), seeds=3, steps=60, chunk=20)
    methods = config.methods
    results = {m: run_batch(config, m, progress=False, trace=config.trace_seeds) for m in methods}
    metrics = pd.concat(
        [frames.metrics_frame(m, r, methods) for m, r in results.items()], ignore_index=True
    )
    trace = pd.concat(
        [frames.tables_frame(m, [0], r, methods) for m, r in results.items()], ignore_index=True
    )
    curves = pd.concat([frames.curves_frame(m, r) for m, r in results.items()], ignore_index=True)
    for name, table in (("metrics.parquet", metrics), ("trace.parquet", trace)):
        assert pq.ParquetFile(tmp_path / name).num_row_groups == 3 * 3, name
        pd.testing.assert_frame_equal(frames.read_table(tmp_path / name), table, check_exact=True)
    assert (tmp_path / "curves.csv").read_text() == curves.to_csv(index=False)


def test_a_job_past_the_dtypes_exact_counts_is_refused_at_once(tmp_path: Path) -> None:
    """steps=1e9 in float32 (counts exact below 2^24) used to start a 10-hour run."""
    done = fig5("steps=1000000000", f"hydra.run.dir={tmp_path / 'run'}")
    assert done.returncode == 2
    assert "steps=1000000000 is not allowed" in done.stderr and "dtype=float32" in done.stderr
    assert str(2**24) in done.stderr and "dtype=float64" in done.stderr
    assert not written(tmp_path)


def test_a_job_larger_than_max_result_gb_is_refused_with_its_estimate(tmp_path: Path) -> None:
    """500 seeds x 3 methods x 1,000,000 steps: 1.5e9 rows of metrics (45 GB), 1.6e8 of
    trace (4.7 GB)."""
    done = fig5("steps=1000000", f"hydra.run.dir={tmp_path / 'run'}")
    assert done.returncode == 2
    assert "max_result_gb=10 allows" in done.stderr, done.stderr
    assert "metrics.parquet: 1,500,000,000 rows" in done.stderr
    assert "curves.csv: 3,000,003 rows" in done.stderr and "50.2 GB" in done.stderr
    assert not written(tmp_path)
    done = fig5("max_result_gb=0", f"hydra.run.dir={tmp_path / 'run'}")
    assert done.returncode == 2 and "max_result_gb=0.0 is not allowed" in done.stderr
    assert not written(tmp_path)


def test_a_job_the_disk_cannot_hold_is_refused_naming_the_disk(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage._replace(free=10_000))
    done = fig5("seeds=3", "steps=20", "world.n_blocks=3", f"hydra.run.dir={tmp_path / 'run'}")
    assert done.returncode == 2
    assert f"{tmp_path / 'run'} has 1e-05 GB free" in done.stderr, done.stderr
    assert "metrics.parquet: 180 rows" in done.stderr and "hydra.run.dir" in done.stderr
    assert not written(tmp_path)
