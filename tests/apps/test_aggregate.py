"""Sweep aggregation: the table of finished runs, its plots, and experiments/aggregate.py."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
import yaml

from jaxcur.analysis import plots, stats, sweep_tables
from jaxcur.core import constants
from jaxcur.io import store
from tests import entry

ROOT = Path(__file__).resolve().parents[2]
ALPHAS = (0.1, 1)
GAMMAS = (0.5, 0.9)
METHODS = ("random", "curiosity")
SEEDS = 3
STEPS = 10
GRID = [(alpha, gamma) for alpha in ALPHAS for gamma in GAMMAS]  # run i is GRID[i]
VALUES = ("final_distance", "final_margin_error", "distance_auc", "margin_error_auc")


def scale(alpha: float, gamma: float, method: str) -> float:
    """Curves grow with alpha and gamma, so the best run is GRID[0] and the worst GRID[-1]."""
    return (1.0 + alpha + 2.0 * gamma) * (0.5 if method == "curiosity" else 1.0)


def run_values(run: int, method: str) -> dict[str, np.ndarray]:
    """[seeds, steps + 1] values of each metric (column 0: before the first step)."""
    alpha, gamma = GRID[run]
    rng = np.random.default_rng([run, METHODS.index(method)])
    decay = np.exp(-np.arange(STEPS + 1) / 4.0)
    return {
        name: scale(alpha, gamma, method) * (k + 1) * decay * rng.uniform(0.8, 1.2, (SEEDS, 1))
        + rng.uniform(0, 0.05, (SEEDS, STEPS + 1))
        for k, name in enumerate(constants.CURVE_METRICS)
    }


def write_run(run_dir: Path, run: int, wall_time: float = 1.0, done: bool = True) -> None:
    """A run directory as experiments/fig5.py leaves it, through the results store."""
    alpha, gamma = GRID[run]
    config = {
        "world": {"n_blocks": 8},
        "agent": {"alpha": float(alpha), "gamma": gamma, "transition_lr": None},
        "methods": list(METHODS),
        "seeds": SEEDS,
        "steps": STEPS,
    }
    writer = store.begin(run_dir, store.identity("fig5", config))
    writer.write_text("config.yaml", yaml.safe_dump(config, sort_keys=False))
    if not done:
        return
    metrics, curves = [], []
    for method in METHODS:
        values = run_values(run, method)
        seed, step = np.meshgrid(np.arange(SEEDS), np.arange(1, STEPS + 1), indexing="ij")
        frame = pd.DataFrame({"method": method, "seed": seed.ravel(), "step": step.ravel()})
        for name, array in values.items():
            frame[name] = array[:, 1:].ravel()
        metrics.append(frame)
        curve = pd.DataFrame({"method": method, "step": np.arange(STEPS + 1)})
        for name, array in values.items():
            mean = array.mean(axis=0)
            sem = array.std(axis=0, ddof=1) / np.sqrt(SEEDS)
            curve[f"{name}_mean"] = mean
            curve[f"{name}_lo"] = mean - stats.Z_95 * sem
            curve[f"{name}_hi"] = mean + stats.Z_95 * sem
        curve["n_seeds"] = SEEDS
        curves.append(curve)
    table = pd.concat(metrics, ignore_index=True)
    table["method"] = pd.Categorical(table["method"], categories=list(METHODS))
    table = table.astype({"seed": np.int32, "step": np.int32})
    for name in ("state", "action", "outcome", "next_state"):
        table[name] = np.int32(0)
    writer.write("metrics.parquet", table.to_parquet)
    curve_table = pd.concat(curves, ignore_index=True)
    writer.write("curves.csv", lambda tmp: curve_table.to_csv(tmp, index=False))
    overrides = [
        f"agent.alpha={alpha}",
        f"agent.gamma={gamma}",
        "++agent.transition_lr=null",
        f"seeds={SEEDS}",
        "hydra.job.chdir=false",
    ]
    meta = {"overrides": overrides, "wall_time_s": wall_time, "git_commit": "abc"}
    writer.write_json("meta.json", meta)
    writer.finish(wall_time_s=wall_time)


def table_of(root: Path) -> pd.DataFrame:
    """`sweep_tables.sweep_table` of every finished run under `root`."""
    finished, _ = store.finished_runs(root)
    kinds = [(run_dir, store.read_marker(run_dir)[1]["kind"]) for run_dir in finished]
    return sweep_tables.sweep_table(root, kinds)


def write_sweep(root: Path, wall_time: float = 1.0) -> Path:
    """Runs 0..3 finished on the 2x2 grid of alpha x gamma, and run 4 unfinished."""
    for run in range(len(GRID)):
        write_run(root / str(run), run, wall_time=wall_time + run)
    write_run(root / "4", 0, done=False)
    (root / "multirun.yaml").write_text("hydra: {}\n")
    return root


@pytest.fixture
def sweep(tmp_path: Path) -> Path:
    return write_sweep(tmp_path / "sweep")


@pytest.fixture
def table(sweep: Path) -> pd.DataFrame:
    return table_of(sweep)


def test_finished_runs_skips_the_unfinished_and_hidden_folders(sweep: Path) -> None:
    write_run(sweep / ".hidden", 0)
    finished, unfinished = store.finished_runs(sweep)
    assert finished == [sweep / str(run) for run in range(len(GRID))]
    assert unfinished == [sweep / "4"]


def test_finished_runs_searches_any_depth_in_natural_order(tmp_path: Path) -> None:
    for name in ("b/10", "b/2", "a/x/1"):
        write_run(tmp_path / name, 0)
    finished, unfinished = store.finished_runs(tmp_path)
    assert finished == [tmp_path / "a/x/1", tmp_path / "b/2", tmp_path / "b/10"]
    assert unfinished == []
    assert list(pd.unique(table_of(tmp_path)["run"])) == ["a/x/1", "b/2", "b/10"]


def test_sweep_table_has_parsed_override_columns(table: pd.DataFrame) -> None:
    keys = ["agent.alpha", "agent.gamma", "agent.transition_lr", "seeds"]
    assert list(table.columns) == ["run", *keys, "method", "seed", *VALUES]
    assert len(table) == len(GRID) * len(METHODS) * SEEDS
    assert table["agent.alpha"].dtype == np.float64
    assert table["agent.gamma"].dtype == np.float64
    assert sorted(table["agent.alpha"].unique()) == [0.1, 1.0]
    assert sorted(table["agent.gamma"].unique()) == [0.5, 0.9]
    assert table["agent.transition_lr"].isna().all()  # "null" -> None
    assert (table["seeds"] == SEEDS).all()
    assert list(pd.unique(table["run"])) == ["0", "1", "2", "3"]  # run 4 is unfinished
    assert table.groupby(["run", "method"]).size().eq(SEEDS).all()
    expected_order = table.sort_values(["run", "method", "seed"]).reset_index(drop=True)
    pd.testing.assert_frame_equal(table, expected_order)


def test_sweep_table_finals_and_areas_are_the_hand_computed_ones(table: pd.DataFrame) -> None:
    for run, (alpha, gamma) in enumerate(GRID):
        for method in METHODS:
            values = run_values(run, method)
            rows = table[(table["run"] == str(run)) & (table["method"] == method)]
            assert list(rows["seed"]) == list(range(SEEDS))
            assert (rows["agent.alpha"] == alpha).all() and (rows["agent.gamma"] == gamma).all()
            for name, array in values.items():
                curve = array[:, 1:]  # steps 1..T; step 0 is not in metrics.parquet
                area = ((curve[:, 1:] + curve[:, :-1]) / 2).sum(axis=1)  # unit step spacing
                np.testing.assert_allclose(rows[f"final_{name}"], curve[:, -1], rtol=1e-12)
                np.testing.assert_allclose(rows[f"{name}_auc"], area, rtol=1e-12)


def test_identical_sweeps_give_equal_tables(tmp_path: Path) -> None:
    first = table_of(write_sweep(tmp_path / "a", wall_time=1.0))
    second = table_of(write_sweep(tmp_path / "b", wall_time=99.0))
    pd.testing.assert_frame_equal(first, second)


def test_parse_override() -> None:
    assert sweep_tables.parse_override("agent.alpha=0.1") == ("agent.alpha", 0.1)
    assert sweep_tables.parse_override("+agent.lr=null") == ("agent.lr", None)
    assert sweep_tables.parse_override("++steps=20") == ("steps", 20)
    assert sweep_tables.parse_override("agent.lr=1e-3") == ("agent.lr", 1e-3)
    assert sweep_tables.parse_override("agent.reward=observed") == ("agent.reward", "observed")
    assert sweep_tables.parse_override("methods=[random,curiosity]") == (
        "methods",
        "[random,curiosity]",
    )
    assert sweep_tables.parse_override("hydra.job.chdir=false") is None
    assert sweep_tables.parse_override("hydra/launcher=joblib") is None
    assert sweep_tables.parse_override("~agent.alpha") is None
    assert sweep_tables.parse_override("~agent.alpha=1") is None


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("agent.transition_lr=null", ("agent.transition_lr", None)),  # null is None
        ("agent.alpha=10", ("agent.alpha", 10)),
        ("agent.alpha=1.5e2", ("agent.alpha", 150.0)),  # YAML 1.1 read this as a string
        ("agent.gamma=.5", ("agent.gamma", 0.5)),
        ("progress=true", ("progress", True)),
        ("tag='1'", ("tag", "1")),  # quoted: a string, not a number
        ("tag='null'", ("tag", "null")),
        ('name="two words"', ("name", "two words")),
        ("grid.alpha=[0.3, 1]", ("grid.alpha", "[0.3, 1]")),  # a list: its text
        ("world={n_blocks:4}", ("world", "{n_blocks:4}")),
        ("agent.alpha=0.1,1,10", ("agent.alpha", "0.1,1,10")),  # a sweep: its text
        ("agent.gamma=interval(0,1)", ("agent.gamma", "interval(0,1)")),
        (
            "agent.alpha=tag(log, interval(0.01, 100))",
            ("agent.alpha", "tag(log, interval(0.01, 100))"),
        ),
        ("seeds=[1,", ("seeds", "[1,")),  # not Hydra's grammar: kept as written
    ],
)
def test_parse_override_reads_values_as_hydra_does(text: str, expected: tuple) -> None:
    key, value = sweep_tables.parse_override(text)
    assert (key, value) == expected
    assert type(value) is type(expected[1])  # 10 stays an int, '1' a string


def rewrite_config(run_dir: Path, **changes: object) -> None:
    """Changes the resolved config a finished run's marker records (dotted keys)."""
    done = json.loads((run_dir / store.DONE).read_text())
    for dotted, value in changes.items():
        *path, last = dotted.split("__")
        node = done["config"]
        for part in path:
            node = node.setdefault(part, {})
        node[last] = value
    (run_dir / store.DONE).write_text(json.dumps(done))


def test_clashing_and_mixed_overrides(tmp_path: Path) -> None:
    for run, extra in enumerate((0.5, "auto")):
        write_run(tmp_path / str(run), run)
        meta = json.loads((tmp_path / str(run) / "meta.json").read_text())
        meta["overrides"] = ["seed=7", f"agent.transition_lr={extra}"]
        (tmp_path / str(run) / "meta.json").write_text(json.dumps(meta))
        rewrite_config(tmp_path / str(run), seed=7, agent__transition_lr=extra)
    table = table_of(tmp_path)
    assert (table["config.seed"] == 7).all()  # the base seed, apart from the seed index
    assert sorted(table["seed"].unique()) == list(range(SEEDS))
    assert sorted(table["agent.transition_lr"].unique()) == ["0.5", "auto"]  # one kind: text
    table.to_parquet(tmp_path / "sweep.parquet")


def test_a_key_never_overridden_has_its_resolved_value(tmp_path: Path) -> None:
    """The default run sits at alpha 1, gamma 0.9 (its config's), not at null; null is the
    config's own null (transition_lr: 1/n); a resolved key that differs is a column even
    where no run overrode it."""
    write_run(tmp_path / "0", 0)  # alpha 0.1, gamma 0.5, overridden
    write_run(tmp_path / "1", 3)
    meta = json.loads((tmp_path / "1" / "meta.json").read_text())
    meta["overrides"] = []  # the default run: nothing overridden
    (tmp_path / "1" / "meta.json").write_text(json.dumps(meta))
    rewrite_config(tmp_path / "1", agent__alpha=1.0, agent__gamma=0.9, chunk=50)
    rewrite_config(tmp_path / "0", chunk=250)
    table = table_of(tmp_path)
    default = table[table["run"] == "1"]
    assert (default["agent.alpha"] == 1.0).all() and (default["agent.gamma"] == 0.9).all()
    assert default["agent.transition_lr"].isna().all()  # the config's null
    assert set(table["chunk"]) == {50, 250}  # never overridden, but it differs
    assert plots.swept_keys(table) == ["agent.alpha", "agent.gamma"]  # chunk shapes no rows


def test_sweep_table_of_nothing_is_empty(tmp_path: Path) -> None:
    table = table_of(tmp_path)
    assert table.empty
    assert list(table.columns) == ["run", "method", "seed", *VALUES]


def test_plots_and_results_agree_on_the_fixed_columns() -> None:
    assert plots.SWEEP_FIXED == sweep_tables.SWEEP_FIXED


def grid_means(table: pd.DataFrame, method: str, value: str, x: str, y: str) -> np.ndarray:
    rows = table[table["method"] == method]
    return rows.groupby([y, x])[value].mean().unstack().to_numpy()


@pytest.mark.parametrize("value", ["final_distance", "distance_auc"])
def test_heatmaps_show_the_mean_over_seeds_on_the_grid(table: pd.DataFrame, value: str) -> None:
    figure = plots.sweep_heatmaps(table, value)
    try:
        panels = [ax for ax in figure.axes if ax.images]
        assert len(figure.axes) == len(METHODS) + 1  # and one shared colorbar
        assert len(panels) == len(METHODS)
        for ax, method in zip(panels, sorted(METHODS), strict=True):  # in table order
            assert ax.get_title() == f"{method}: mean {value}"
            assert ax.get_xlabel() == "agent.alpha"
            assert ax.get_ylabel() == "agent.gamma"
            expected = grid_means(table, method, value, "agent.alpha", "agent.gamma")
            np.testing.assert_allclose(np.ma.getdata(ax.images[0].get_array()), expected)
            assert [t.get_text() for t in ax.get_xticklabels()] == ["0.1", "1"]
            assert [t.get_text() for t in ax.get_yticklabels()] == ["0.5", "0.9"]
            assert sorted(t.get_text() for t in ax.texts) == sorted(
                f"{v:.3g}" for v in expected.ravel()
            )
    finally:
        plt.close(figure)


def test_heatmaps_never_average_over_a_third_key(table: pd.DataFrame) -> None:
    """A third swept key gets a row of panels per value, each titled with it (averaged over,
    zeta=2's zeros would halve every cell)."""
    wider = pd.concat([table.assign(zeta=1), table.assign(zeta=2, final_distance=0.0)])
    figure = plots.sweep_heatmaps(wider, "final_distance")
    try:
        panels = [ax for ax in figure.axes if ax.images]
        assert len(panels) == 2 * len(METHODS)  # a row per zeta, a panel per method
        expected = grid_means(table, "curiosity", "final_distance", "agent.alpha", "agent.gamma")
        by_title = {ax.get_title(): ax for ax in panels}
        ones = by_title["curiosity: mean final_distance\nzeta=1"]
        assert (ones.get_xlabel(), ones.get_ylabel()) == ("agent.alpha", "agent.gamma")
        np.testing.assert_allclose(ones.images[0].get_array(), expected)
        twos = by_title["curiosity: mean final_distance\nzeta=2"]
        np.testing.assert_allclose(twos.images[0].get_array(), 0.0)
    finally:
        plt.close(figure)


def test_a_third_key_that_is_null_in_some_rows_is_one_row_of_panels(
    table: pd.DataFrame,
) -> None:
    """A null third key read from a float column (NaN, as parquet gives it back) is one level,
    not a row of empty panels per NaN row."""
    wider = pd.concat([table.assign(zeta=np.nan), table.assign(zeta=0.1, final_distance=0.0)])
    figure = plots.sweep_heatmaps(wider, "final_distance")
    try:
        panels = [ax for ax in figure.axes if ax.images]
        assert len(panels) == 2 * len(METHODS)
        titles = {ax.get_title().split("\n")[1] for ax in panels}
        assert titles == {"zeta=null", "zeta=0.1"}
        assert all(np.isfinite(ax.images[0].get_array()).all() for ax in panels)
    finally:
        plt.close(figure)


def test_one_swept_key_gives_points(table: pd.DataFrame) -> None:
    line = table[table["agent.gamma"] == 0.9]
    figure = plots.sweep_heatmaps(line, "final_distance")
    try:
        assert len(figure.axes) == len(METHODS)
        for ax, method in zip(figure.axes, sorted(METHODS), strict=True):
            assert not ax.images
            assert ax.get_xlabel() == "agent.alpha"
            assert ax.get_title() == f"{method}: mean final_distance"
            (drawn,) = ax.get_lines()
            means = line[line["method"] == method].groupby("agent.alpha")["final_distance"].mean()
            np.testing.assert_allclose(drawn.get_xdata(), means.index)
            np.testing.assert_allclose(drawn.get_ydata(), means.to_numpy())
            assert [t.get_text() for t in ax.texts] == [f"{v:.3g}" for v in means]
    finally:
        plt.close(figure)


def test_no_swept_key_plots_over_the_runs(table: pd.DataFrame) -> None:
    figure = plots.sweep_heatmaps(table[table["run"] == "2"], "distance_auc")
    try:
        assert figure.axes[0].get_xlabel() == "run"
        assert len(figure.axes[0].get_lines()[0].get_ydata()) == 1
    finally:
        plt.close(figure)


def test_heatmaps_reject_an_unknown_value(table: pd.DataFrame) -> None:
    with pytest.raises(ValueError, match="'speed'"):
        plots.sweep_heatmaps(table, "speed")


def test_best_worst_curves(sweep: Path) -> None:
    curves = {
        "agent.alpha=0.1 agent.gamma=0.5": pd.read_csv(sweep / "0" / "curves.csv"),
        "agent.alpha=1 agent.gamma=0.9": pd.read_csv(sweep / "3" / "curves.csv"),
    }
    best, worst = curves
    figure = plots.best_worst_curves(curves, best, worst, "curiosity")
    try:
        (ax,) = figure.axes
        lines = ax.get_lines()
        assert [line.get_label() for line in lines] == [f"best: {best}", f"worst: {worst}"]
        for line, key in zip(lines, (best, worst), strict=True):
            frame = curves[key][curves[key]["method"] == "curiosity"]
            np.testing.assert_allclose(line.get_ydata(), frame["distance_mean"])
        assert len(ax.collections) == 2  # the 95% bands
    finally:
        plt.close(figure)
    with pytest.raises(ValueError, match="nope"):
        plots.best_worst_curves(curves, best, "nope", "curiosity")


def aggregate(*args: str | Path) -> entry.Done:
    """jaxcur-aggregate in this process (`tests.entry`)."""
    return entry.run("aggregate", *args, cwd=ROOT)


def test_cli_writes_the_table_and_plots(sweep: Path) -> None:
    done = aggregate(sweep)
    assert done.returncode == 0, done.stderr
    assert f"found {len(GRID)} finished run(s)" in done.stdout
    assert f"skipped unfinished run {sweep / '4'}" in done.stdout
    # the best and worst runs, and the best configuration, are named by their parameters
    assert "curiosity: best run 0: agent.alpha=0.1 agent.gamma=0.5 " in done.stdout
    assert "curiosity: worst run 3: agent.alpha=1.0 agent.gamma=0.9 " in done.stdout
    summary = pd.read_csv(sweep / "aggregate" / "summary.csv")
    table = table_of(sweep)
    for method in METHODS:
        rows = summary[summary["method"] == method].sort_values("rank")
        means = table[table["method"] == method].groupby(["agent.alpha", "agent.gamma"])
        means = means["final_distance"].mean().sort_values()
        assert list(zip(rows["agent.alpha"], rows["agent.gamma"], strict=True)) == list(means.index)
        np.testing.assert_allclose(rows["mean"], means.to_numpy())
        assert (rows["lo"] <= rows["mean"]).all() and (rows["mean"] <= rows["hi"]).all()
        best = rows.iloc[0]
        alpha, gamma = means.index[0]
        assert f"{method}: best agent.alpha={float(alpha)!r} agent.gamma={float(gamma)!r}: " in (
            done.stdout
        )
        assert rows.iloc[1]["paired"]  # the same seeds: paired
        assert best["vs_best"] == 0 and rows.iloc[1]["vs_best"] > 0
    written = pd.read_parquet(sweep / "aggregate" / "sweep.parquet")
    pd.testing.assert_frame_equal(written, table_of(sweep), check_dtype=False)
    for name in ("heatmap_final_distance.png", "heatmap_distance_auc.png", "best_worst.png"):
        assert (sweep / "aggregate" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert not list(sweep.rglob(".*.tmp")), "no temporary files are left behind"
    for run in range(len(GRID)):
        store.verify(sweep / str(run))  # the runs themselves are untouched


def test_cli_fails_on_a_missing_dir_or_no_finished_run(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere"
    done = aggregate(missing)
    assert done.returncode == 2
    assert str(missing) in done.stderr
    write_run(tmp_path / "empty" / "0", 0, done=False)
    done = aggregate(tmp_path / "empty")
    assert done.returncode == 2
    assert str(tmp_path / "empty") in done.stderr and "no finished run" in done.stderr
    assert "skipped unfinished run" in done.stdout
    assert not (tmp_path / "empty" / "aggregate").exists()


def test_cli_fails_on_an_unknown_method(sweep: Path) -> None:
    done = aggregate(sweep, "--method", "optimistic")
    assert done.returncode == 2
    assert "'optimistic'" in done.stderr


def test_heatmaps_take_a_key_that_is_null_in_some_runs(table: pd.DataFrame) -> None:
    """A fig5 run that left gamma at its default beside runs that set it (a mixed root)."""
    mixed = table.copy()
    mixed.loc[mixed["run"] == "0", "agent.gamma"] = None
    figure = plots.sweep_heatmaps(mixed, "final_distance")
    try:
        assert figure.axes[0].get_ylabel() == "agent.gamma"
        assert "null" in [t.get_text() for t in figure.axes[0].get_yticklabels()]
    finally:
        plt.close(figure)


def test_runs_that_measure_different_things_are_never_pooled(sweep: Path) -> None:
    """Runs 2 and 3 ran 20 steps: they are aggregated apart from 0 and 1, each group with its
    own table, heatmaps, summary and best run, and the output says what set them apart."""
    for run in ("2", "3"):
        rewrite_config(sweep / run, steps=20)
    done = aggregate(sweep)
    assert done.returncode == 0, done.stderr
    assert "set apart: the runs differ in steps, which shape the metric" in done.stdout
    for label, runs in (("steps=10", {"0", "1"}), ("steps=20", {"2", "3"})):
        out = sweep / "aggregate" / label
        written = pd.read_parquet(out / "sweep.parquet")
        assert set(written["run"]) == runs
        summary = pd.read_csv(out / "summary.csv")
        assert len(summary) == len(METHODS) * 2  # two configurations a method, in this group
        assert (out / "heatmap_final_distance.png").is_file()
    assert not (sweep / "aggregate" / "sweep.parquet").exists()  # no pooled table


def test_the_summary_counts_a_seed_of_one_configuration_once() -> None:
    """A fig5 job and a grid point of the same values ran the same seeds identically: their
    rows are one configuration's seeds once, not twice (an interval twice too narrow)."""
    rows = pd.DataFrame(
        {
            "run": ["job/0"] * 3 + ["sweep/alpha=0.5"] * 3 + ["job/1"] * 3,
            "agent.alpha": [0.5] * 6 + [2.0] * 3,
            "method": "curiosity",
            "seed": [0, 1, 2] * 3,
            "final_distance": [4.0, 5.0, 9.0] * 2 + [6.0, 7.0, 8.0],
        }
    )
    summary = sweep_tables.summary(rows, ["agent.alpha"], resamples=500)
    assert list(summary["n_seeds"]) == [3, 3]
    first = summary.iloc[0]
    assert first["agent.alpha"] == 0.5 and first["mean"] == pytest.approx(6.0)
    alone = stats.bootstrap([np.array([4.0, 5.0, 9.0])], stats.mean, resamples=500)
    assert (first["lo"], first["hi"]) == pytest.approx((float(alone.lo), float(alone.hi)))
    assert bool(summary.iloc[1]["paired"])


def set_code(run_dir: Path, **code: object) -> dict:
    """Rewrites the code version a finished run's DONE.json records (as if another checkout
    wrote it: a sweep resumed after a code change); returns the new version."""
    marker = json.loads((run_dir / store.DONE).read_text())
    marker["code"] = marker["code"] | code
    (run_dir / store.DONE).write_text(json.dumps(marker))
    return marker["code"]


def test_runs_of_different_code_are_named_and_refused_with_strict(sweep: Path) -> None:
    assert "warning" not in aggregate(sweep).stderr  # one checkout wrote them all
    here = store.code_label(store.code_version())
    set_code(sweep / "2", commit="0123456789abcdef" * 2 + "01234567", dirty=True)
    set_code(sweep / "3", stream=constants.STREAM + 1)
    other = f"012345678+dirty, stream {constants.STREAM}"
    strict = aggregate(sweep, "--strict")
    assert strict.returncode == 2
    assert (
        f"error: runs of different code side by side: {here}, stream {constants.STREAM}: 0, 1; "
        f"{other}: 2; {here}, stream {constants.STREAM + 1}: 3; refused (--strict)"
    ) in strict.stderr
    warned = aggregate(sweep)
    assert warned.returncode == 0, warned.stderr
    assert f"warning: runs of different code side by side: {here}" in warned.stderr
    assert f"{other}: 2" in warned.stderr and "(--strict refuses them)" in warned.stderr


def test_a_strict_aggregate_of_mixed_code_writes_nothing(sweep: Path) -> None:
    set_code(sweep / "1", dirty=not store.code_version()["dirty"])
    done = aggregate(sweep, "--strict")
    assert done.returncode == 2 and "refused (--strict)" in done.stderr
    assert not (sweep / "aggregate").exists()
