"""jaxcur-sweep's outputs: a vectorized sweep writes curves, a figure and intervals like a
fig5 run, and a null stays a null (its refusals and trust: tests/apps/test_trust.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from jaxcur.io import store
from tests import entry

ROOT = Path(__file__).resolve().parents[2]
GRID = ("grid.alpha=[0.3,1]", "grid.gamma=[0.9]", "grid.transition_lr=[null,0.5]")
SWEEP = ("seeds=4", "steps=20", "methods=[random,curiosity]", "progress=false")
OUTPUTS = ("sweep.parquet", "curves.csv", "summary.csv", "sweep.png", "heatmap_final_distance.png")


@pytest.fixture(scope="module")
def sweep_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, entry.Done]:
    out = tmp_path_factory.mktemp("sweep") / "run"
    done = entry.run("sweep", *GRID, *SWEEP, f"hydra.run.dir={out}", cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return out, done


def test_a_sweep_writes_curves_summary_and_figures_in_its_manifest(sweep_run) -> None:
    run_dir, _ = sweep_run
    manifest = store.verify(run_dir)
    for name in OUTPUTS:
        assert (run_dir / name).stat().st_size > 0, name
        assert name in manifest["files"], name


def test_a_null_in_the_grid_is_a_null_in_the_table(sweep_run) -> None:
    run_dir, _ = sweep_run
    column = pq.read_table(run_dir / "sweep.parquet").column("transition_lr")
    assert column.null_count == len(column) // 2  # half the points have transition_lr=null
    assert not np.isnan(column.drop_null().to_numpy()).any()
    assert sorted(column.drop_null().to_numpy()) == [0.5] * (len(column) // 2)


def test_the_curves_are_each_points_mean_over_seeds(sweep_run) -> None:
    run_dir, _ = sweep_run
    table = pd.read_parquet(run_dir / "sweep.parquet")
    curves = pd.read_csv(run_dir / "curves.csv")
    keys = ["alpha", "gamma", "transition_lr"]
    assert len(curves) == 2 * 4 * 21  # methods x points x steps 0..20
    assert (curves["distance_lo"] <= curves["distance_mean"]).all()
    assert (curves["distance_mean"] <= curves["distance_hi"]).all()
    last = curves[curves["step"] == 20].fillna({"transition_lr": -1})
    finals = table.astype({"transition_lr": float, "final_distance": float})
    finals = finals.fillna({"transition_lr": -1})
    finals = finals.groupby(["method", *keys])["final_distance"].mean()
    for _, row in last.iterrows():
        point = (row["method"], row["alpha"], row["gamma"], row["transition_lr"])
        np.testing.assert_allclose(row["distance_mean"], finals[point], rtol=1e-12)
    assert (curves["n_seeds"] == 4).all()


def test_the_summary_ranks_every_point_and_names_the_best(sweep_run) -> None:
    run_dir, done = sweep_run
    summary = pd.read_csv(run_dir / "summary.csv")
    assert sorted(summary["method"].unique()) == ["curiosity", "random"]
    for method, rows in summary.groupby("method"):
        assert list(rows["rank"]) == [1, 2, 3, 4]
        assert rows["mean"].is_monotonic_increasing
        assert (rows["lo"] <= rows["mean"]).all() and (rows["mean"] <= rows["hi"]).all()
        assert rows["paired"].iloc[1:].all()  # every point runs the same seeds
        best = rows.iloc[0]
        spelled = "null" if pd.isna(best["transition_lr"]) else repr(float(best["transition_lr"]))
        alpha, gamma = float(best["alpha"]), float(best["gamma"])
        name = f"alpha={alpha!r} gamma={gamma!r} transition_lr={spelled}"
        assert f"{method}: best {name}: final distance" in done.stdout + done.stderr


def test_compare_against_a_method_matches_each_grid_point(sweep_run, tmp_path: Path) -> None:
    """`--against random` compares each grid point's curiosity with random at that point,
    not with one random group picked among four."""
    from jaxcur.analysis import compare

    run_dir, _ = sweep_run
    groups, _ = compare.read_groups([run_dir])
    assert len(groups) == 8
    pairs = compare.pairs(groups, "random")
    assert len(pairs) == 4
    for group, baseline in pairs:
        assert (group.method, baseline.method) == ("curiosity", "random")
        assert group.label.removeprefix("curiosity") == baseline.label.removeprefix("random")
        assert group.params == baseline.params
    done = entry.run(
        "compare",
        run_dir,
        "--against",
        "random",
        "--resamples",
        "200",
        "--out",
        tmp_path / "c",
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr
    table = pd.read_csv(tmp_path / "c" / "stats.csv")
    differences = table[(table["table"] == "difference") & (table["statistic"] == "mean")]
    assert len(differences[differences["point"] == "final"]) == 4
    for row in differences.itertuples():
        assert row.group.removeprefix("curiosity") == row.baseline.removeprefix("random")


def test_compare_ranks_a_study_against_its_best(sweep_run, tmp_path: Path) -> None:
    """8 groups (4 grid points x 2 methods): ranked against the best, not 28 pairs."""
    run_dir, _ = sweep_run
    table = pd.read_parquet(run_dir / "sweep.parquet").astype({"final_distance": float})
    out = tmp_path / "c"
    done = entry.run("compare", run_dir, "--resamples", "200", "--out", out, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert "note: 8 groups: each is compared with the best by mean final distance" in done.stdout
    ranked = pd.read_csv(out / "ranked.csv")
    assert list(ranked["rank"]) == list(range(1, 9))
    assert ranked["mean"].is_monotonic_increasing
    # the same ranking as the table's own means per method and point
    keys = ["method", "alpha", "gamma", "transition_lr"]
    means = table.fillna({"transition_lr": -1}).groupby(keys)["final_distance"].mean()
    np.testing.assert_allclose(ranked["mean"], np.sort(means.to_numpy()), rtol=1e-9)
    best = ranked.iloc[0]
    assert best["vs_best"] == 0 and pd.isna(best["p_lower"])
    assert ranked["paired"].iloc[1:].all()  # every grid point runs the same seeds
    assert (ranked["vs_best_lo"] <= ranked["vs_best"]).all()
    assert (ranked["vs_best"].iloc[1:] >= 0).all()  # behind the best, by its mean
    stats_table = pd.read_csv(out / "stats.csv")
    differences = stats_table[stats_table["table"] == "difference"]
    assert set(differences["baseline"]) == {best["group"]}  # 7 pairs, each with the best
    assert len(set(differences["group"])) == 7
    text = (out / "stats.md").read_text()
    title = "### distance at the final step: every group ranked, each against the best"
    assert text.startswith(f"{title} ({best['group']})")
    assert (out / "ranked.png").stat().st_size > 0
    assert "ranked.png" in store.verify(out)["files"]
