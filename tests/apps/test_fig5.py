"""The Fig. 5 entry point end to end, and the figure's matplotlib objects."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jaxcur.analysis import plots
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
