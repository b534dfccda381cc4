"""jaxcur-compare and jaxcur.analysis.compare: every run kind read, pairing, the tables.

The entry points run in this process (`tests.entry`, and `test_trust.script` for the runs
the checks read): none of these checks needs a process.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jaxcur.analysis import compare, stats
from jaxcur.core import constants
from jaxcur.io import store
from tests import entry
from tests.apps.test_trust import GRID_A, SWEEP, TINY, script
from tests.robot.test_play import play

ROOT = Path(__file__).resolve().parents[2]


def copy(source: Path, target: Path) -> None:
    """`cp -r source target`: the files and their modes, not their times."""
    shutil.copytree(source, target, copy_function=shutil.copy)


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Finished runs of every kind: two fig5 runs (base seeds 0 and 1), a vectorized sweep,
    two robot play runs, a bench, a perception_eval and a compare run; and one unfinished
    fig5 run."""
    root = tmp_path_factory.mktemp("kinds")
    for name, seed in (("fig5", 0), ("fig5_seed1", 1)):
        done = script(
            "fig5",
            *TINY,
            "methods=[random,curiosity]",
            f"seed={seed}",
            f"hydra.run.dir={root / name}",
        )
        assert done.returncode == 0, done.stderr
    done = script("sweep", *GRID_A, *SWEEP, f"hydra.run.dir={root / 'sweep'}")
    assert done.returncode == 0, done.stderr
    for seed in (1, 2):  # a stand-in run as experiments/play.py finishes it
        player = play(root / "play" / f"s{seed}", 4, seed=seed)
        player.writer.finish(interactions_done=4)
    for kind in ("bench", "perception_eval", "compare"):  # kinds without seeds' results
        writer = store.begin(root / kind, store.identity(kind, {"seeds": [1]}))
        writer.write_text("out.json", "{}\n")
        writer.finish()
    store.begin(root / "killed", store.identity("fig5", {"seeds": 2}))  # never finished
    return root


def metrics_of(run_dir: Path) -> pd.DataFrame:
    return pd.read_parquet(run_dir / "metrics.parquet")


def test_read_groups_reads_every_kind_and_skips_the_rest(root: Path) -> None:
    groups, notes = compare.read_groups([root])
    by_kind = {kind: [g for g in groups if g.kind == kind] for kind in compare.KINDS}
    by_kind["fig5"].sort(key=lambda g: str(g.runs[0]))  # runs come in natural order
    # each group named by its method and the parameters that differ between the groups
    fig5 = "agent.alpha=1.0 seed={} seeds=3 world.n_blocks=3"
    assert [g.label for g in by_kind["fig5"]] == [
        f"random [{fig5.format(0)}]",
        f"curiosity [{fig5.format(0)}]",
        f"random [{fig5.format(1)}]",
        f"curiosity [{fig5.format(1)}]",
    ]
    assert [g.label for g in by_kind["sweep"]] == [
        "curiosity [agent.alpha=0.3 seed=0 seeds=4 world.n_blocks=8]",
        "curiosity [agent.alpha=1.0 seed=0 seeds=4 world.n_blocks=8]",
    ]
    alone, _ = compare.read_groups([root / "sweep"])  # of the sweep alone, only alpha differs
    assert [g.label for g in alone] == [
        "curiosity [agent.alpha=0.3]",
        "curiosity [agent.alpha=1.0]",
    ]
    (robot,) = by_kind["play"]
    assert robot.label == "robot curiosity" and robot.seeds.tolist() == [1, 2]
    assert robot.states.shape == (2, 4) and robot.finals == {} and robot.n_blocks == 3
    for run_dir in (root / "play" / "s1", root / "play" / "s2"):
        log = pd.read_parquet(run_dir / "interactions.parquet")
        assert log["state"].tolist() in robot.states.tolist()
    assert any(f"skipped {root / 'bench'}: a benchmark run" in note for note in notes)
    assert any(f"skipped {root / 'perception_eval'}: a perception" in note for note in notes)
    assert any(f"skipped {root / 'compare'}: a comparison" in note for note in notes)
    assert any(f"skipped unfinished run {root / 'killed'}" in note for note in notes)
    # the values are the run's own: final distance and area per seed
    curiosity = by_kind["fig5"][1]
    metrics = metrics_of(root / "fig5")
    rows = metrics[metrics["method"] == "curiosity"].sort_values(["seed", "step"])
    final = rows[rows["step"] == rows["step"].max()]["distance"].to_numpy()
    np.testing.assert_allclose(curiosity.at("final"), final)
    np.testing.assert_allclose(curiosity.at(20), final)
    by_seed = rows.pivot(index="seed", columns="step", values="distance").to_numpy()
    np.testing.assert_allclose(curiosity.at("auc"), np.trapezoid(by_seed, np.arange(1, 21)))
    assert curiosity.at(21) is None and by_kind["sweep"][0].at(10) is None
    sweep = pd.read_parquet(root / "sweep" / "sweep.parquet")
    first = sweep[sweep["alpha"] == 0.3].sort_values("seed")
    np.testing.assert_allclose(by_kind["sweep"][0].at("final"), first["final_distance"])


def test_pairing_follows_the_true_models(root: Path) -> None:
    groups, _ = compare.read_groups([root])
    fig5 = sorted((g for g in groups if g.kind == "fig5"), key=lambda g: str(g.runs[0]))
    sweep = [g for g in groups if g.kind == "sweep"]
    assert compare.paired(fig5[0], fig5[1])  # the methods of one run share seeds
    assert not compare.paired(fig5[1], fig5[3])  # base seed 0 against base seed 1
    assert compare.paired(sweep[0], sweep[1])  # grid points of one world and base seed
    assert not compare.paired(fig5[1], sweep[0])  # 3 blocks against the sweep's 8


def test_statistics_are_the_direct_computations(root: Path) -> None:
    groups, _ = compare.read_groups([root / "fig5"])
    table = compare.statistics(groups, [10, "final", "auc"], threshold=15.0, resamples=500)
    random, curiosity = groups
    row = table[(table["table"] == "aggregate") & (table["group"] == "curiosity")]
    final = row[(row["point"] == "final") & (row["statistic"] == "mean")].iloc[0]
    assert final["value"] == pytest.approx(curiosity.at("final").mean())
    assert final["n_seeds"] == 3
    iqm = row[(row["point"] == "step 10") & (row["statistic"] == "iqm")].iloc[0]
    assert iqm["value"] == pytest.approx(stats.iqm(curiosity.at(10)))
    diff = table[(table["table"] == "difference") & (table["statistic"] == "mean")]
    at_final = diff[diff["point"] == "final"].iloc[0]
    assert (at_final["group"], at_final["baseline"], at_final["paired"]) == (
        "curiosity",
        "random",
        True,
    )
    assert at_final["value"] == pytest.approx((curiosity.at("final") - random.at("final")).mean())
    reach = table[table["table"] == "steps_to_reach"].set_index("group")
    for group in groups:
        steps = stats.steps_to_reach(group.curves, group.steps, 15.0)
        assert reach.loc[group.label, "value"] == pytest.approx(np.median(steps))
    improvement = table[table["table"] == "improvement"]
    assert improvement["point"].tolist() == ["step 10", "final", "AUC"]  # not vacuously true
    assert (improvement["group"] == "curiosity").all()
    assert (improvement["baseline"] == "random").all()
    assert improvement["value"].between(0, 1).all()


def test_crossover_names_the_overtaking_step() -> None:
    curve = pd.DataFrame(
        {
            "group": "b",
            "baseline": "a",
            "step": [1, 2, 3, 4, 5, 6],
            "lo": [0.1, 0.2, -0.5, -0.9, -0.8, -0.7],
            "hi": [0.5, 0.6, 0.1, -0.1, 0.05, -0.2],
        }
    )
    assert compare.crossover(curve) == (
        "a significantly ahead of b at 2 of the 6 steps evaluated, between steps 1 and 2; "
        "b significantly ahead of a at every step evaluated from 6"
    )


def run_compare(*args: str | Path) -> entry.Done:
    """jaxcur-compare in this process (`tests.entry`; argparse: the arguments in order)."""
    return entry.run("compare", *args, cwd=ROOT)


def test_cli_writes_a_verified_comparison(root: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    done = run_compare(root / "fig5", root / "play", "--resamples", "300", "--out", out)
    assert done.returncode == 0, done.stderr
    assert "comparing 3 group(s): random (3 seeds), curiosity (3 seeds), robot curiosity" in (
        done.stdout
    )
    assert "| curiosity − random | yes |" in done.stdout
    marker = store.verify(out)
    assert marker["kind"] == "compare"
    expected = {"stats.csv", "stats.md", "curves.csv", "curves.png", "paired.csv", "paired.png"}
    assert expected | {"profiles.png", "stages.csv", "stages.png"} == set(marker["files"])
    table = pd.read_csv(out / "stats.csv")
    assert set(table["table"]) == {
        "aggregate",
        "difference",
        "improvement",
        "steps_to_reach",
        "reached",
    }
    assert (out / "stats.md").read_text() in done.stdout
    stages = pd.read_csv(out / "stages.csv")
    robot = stages[stages["group"] == "robot curiosity"]
    assert sorted(robot["height"].unique()) == [0, 1, 2]
    sums = robot.groupby("step")["mean"].sum()
    np.testing.assert_allclose(sums, 1.0)
    again = run_compare(root / "fig5", root / "play", "--resamples", "300", "--out", out)
    assert again.returncode == 0 and "already holds this comparison" in again.stdout
    other = run_compare(root / "fig5", "--resamples", "300", "--out", out)
    assert other.returncode == 2 and "holds a finished run of another config" in other.stderr
    assert store.verify(out) == marker


def test_cli_refuses_bad_input_before_any_work(root: Path, tmp_path: Path) -> None:
    for args, message in (
        (["--steps", "0"], "'0' is not allowed: expected a step"),
        (["--threshold", "nan"], "'nan' is not allowed: expected a finite number"),
        (["--resamples", "-3"], "'-3' is not allowed: expected an integer >= 1"),
        (["--metric", "speed"], "invalid choice: 'speed'"),
    ):
        done = run_compare(root / "fig5", *args, "--out", tmp_path / "x")
        assert done.returncode == 2 and message in done.stderr, done.stderr
    missing = run_compare(tmp_path / "nowhere", "--out", tmp_path / "x")
    assert missing.returncode == 2 and "does not exist" in missing.stderr
    nothing = run_compare(root / "bench", "--out", tmp_path / "x")
    assert nothing.returncode == 2 and "has seeds to compare" in nothing.stderr
    assert not (tmp_path / "x").exists()


def test_cli_names_a_changed_file(root: Path, tmp_path: Path) -> None:
    changed = tmp_path / "copy"
    copy(root / "fig5", changed)
    (changed / "curves.csv").write_text("step\n0\n")
    done = run_compare(changed, "--out", tmp_path / "x")
    assert done.returncode == 2
    assert f"{changed / 'curves.csv'} does not match its size" in done.stderr
    assert "jaxcur-compare reads finished runs only" in done.stderr


def test_against_compares_each_method_with_one(root: Path) -> None:
    groups, _ = compare.read_groups([root / "sweep"])
    labels = [g.label for g in groups]
    pairs = compare.pairs(groups, labels[1])
    assert [(a.label, b.label) for a, b in pairs] == [(labels[0], labels[1])]
    assert len(compare.pairs(groups)) == 1
    with pytest.raises(ValueError, match="--against 'nope' is not allowed: expected one of"):
        compare.pairs(groups, "nope")
    done = run_compare(root / "fig5", "--against", "nope", "--out", root / "never")
    assert done.returncode == 2 and "--against 'nope' is not allowed" in done.stderr
    assert not (root / "never").exists()


def test_a_play_seed_counts_once(root: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    copy(root / "play" / "s1", again)
    groups, notes = compare.read_groups([root / "play", again])
    (robot,) = groups
    assert robot.seeds.tolist() == [1, 2] and robot.states.shape == (2, 4)
    assert any("have one config and seed 1; only" in note for note in notes)


def test_the_cli_offers_the_metrics_that_have_curves() -> None:
    """jaxcur-compare lists --metric's choices before importing pandas (usage errors stay
    instant): they are the results' curve metrics."""
    from jaxcur.apps import compare as app
    from jaxcur.core import constants

    assert app.parse_args(["d"]).metric in constants.CURVE_METRICS
    with pytest.raises(SystemExit):
        app.parse_args(["d", "--metric", "reward"])
    assert app.parse_args(["d", "--metric", "margin_error"]).metric == "margin_error"


def test_runs_of_one_base_seed_are_paired_on_their_common_seeds(root: Path, tmp_path: Path) -> None:
    """A 5-seed run beside the 3-seed run of the same base seed: seeds 0..2 are the same
    seeds (the same true models), so their differences are paired over those three."""
    wider = tmp_path / "five"
    done = script("fig5", *TINY, "methods=[random,curiosity]", "seeds=5", f"hydra.run.dir={wider}")
    assert done.returncode == 0, done.stderr
    groups, _ = compare.read_groups([root / "fig5", wider])
    labels = [g.label for g in groups]
    assert labels == [f"{m} [seeds={n}]" for n in (3, 5) for m in ("random", "curiosity")]
    small, large = groups[1], groups[3]
    assert compare.paired(large, small)
    table = compare.statistics([small, large], ["final"], threshold=3.0, resamples=200)
    diff = table[(table["table"] == "difference") & (table["statistic"] == "mean")].iloc[0]
    assert diff["paired"] and diff["n_seeds"] == 3
    expected = (large.at("final")[:3] - small.at("final")).mean()
    assert diff["value"] == pytest.approx(expected)
    (note,) = compare.pairing_notes([small, large])
    assert "paired on their 3 common seeds" in note and "has 5" in note
    out = run_compare(root / "fig5", wider, "--resamples", "200", "--out", tmp_path / "out")
    assert out.returncode == 0, out.stderr
    assert "paired on their 3 common seeds" in out.stdout


def test_a_step_past_the_end_is_an_error_and_writes_nothing(root: Path, tmp_path: Path) -> None:
    done = run_compare(root / "fig5", "--steps", "10", "50", "--out", tmp_path / "x")
    assert done.returncode == 2
    assert "--steps 50 is past the end of random (" in done.stderr and "20 steps)" in done.stderr
    assert not (tmp_path / "x").exists()
    default = run_compare(root / "fig5", "--resamples", "200", "--out", tmp_path / "y")
    assert default.returncode == 0, default.stderr
    assert "note: step 100 is past the end of random" in default.stdout  # said, not silent


def test_a_non_finite_value_is_an_error_naming_where_it_is(root: Path, tmp_path: Path) -> None:
    """A finished run (its manifest intact) holding a NaN: named by method, run, seed and
    step, and nothing written."""
    marker = store.verify(root / "fig5")
    bad = tmp_path / "nan"
    metrics = metrics_of(root / "fig5")
    at = (metrics["method"] == "curiosity") & (metrics["seed"] == 1) & (metrics["step"] == 7)
    metrics.loc[at, "distance"] = np.nan
    writer = store.begin(bad, store.identity("fig5", marker["config"]))
    writer.write("metrics.parquet", lambda tmp: metrics.to_parquet(tmp))
    writer.finish()
    done = run_compare(bad, "--out", tmp_path / "x")
    assert done.returncode == 2
    assert f"curiosity: a non-finite value (nan) in run {bad}, seed 1, step 7" in done.stderr
    assert not (tmp_path / "x").exists()


def test_the_default_threshold_is_one_per_placement_height(root: Path, tmp_path: Path) -> None:
    import dataclasses

    groups, _ = compare.read_groups([root / "fig5"])
    assert compare.default_threshold(groups) == 3.0  # N = 3
    wider = dataclasses.replace(groups[0], label="eight", n_blocks=8)
    with pytest.raises(ValueError, match=r"the runs have \[3, 8\] placement heights"):
        compare.default_threshold([*groups, wider])
    done = run_compare(root / "fig5", "--resamples", "200", "--out", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    reached = pd.read_csv(tmp_path / "out" / "stats.csv")
    assert set(reached[reached["table"] == "reached"]["point"]) == {"<= 3"}


def test_curves_of_several_groups_of_one_method_differ_in_colour(root: Path) -> None:
    import matplotlib.pyplot as plt

    from jaxcur.analysis import plots

    groups, _ = compare.read_groups([root / "fig5", root / "fig5_seed1"])
    bands = pd.concat([compare.curve_bands(g, resamples=100, seed=0) for g in groups])
    figure = plots.compare_curves(bands, "distance")
    try:
        lines = figure.axes[0].get_lines()
        assert [line.get_label() for line in lines] == [g.label for g in groups]
        assert len({line.get_color() for line in lines}) == 4  # two groups of each method
    finally:
        plt.close(figure)
    alone, _ = compare.read_groups([root / "fig5"])  # one group a method: the method's colour
    figure = plots.compare_curves(
        pd.concat([compare.curve_bands(g, resamples=100, seed=0) for g in alone]), "distance"
    )
    try:
        colours = [line.get_color() for line in figure.axes[0].get_lines()]
        assert colours == [plots.METHOD_STYLE[g.method]["color"] for g in alone]
    finally:
        plt.close(figure)


def test_by_pools_replicate_runs_of_other_base_seeds(root: Path, tmp_path: Path) -> None:
    """--by agent.alpha: the runs of base seeds 0 and 1 (one config) are one group a method,
    of their 6 seeds, unpaired; pooling runs that share seeds is refused."""
    groups, _ = compare.read_groups([root / "fig5", root / "fig5_seed1"])
    pooled, notes = compare.regroup(groups, ["agent.alpha"])
    assert [g.label for g in pooled] == ["random [agent.alpha=1.0]", "curiosity [agent.alpha=1.0]"]
    curiosity = pooled[1]
    assert len(curiosity.seeds) == 6 and curiosity.key is None
    parts = [g for g in groups if g.method == "curiosity"]
    np.testing.assert_array_equal(
        curiosity.at("final"), np.concatenate([g.at("final") for g in parts])
    )
    assert any("2 groups pooled, 6 seeds" in note for note in notes)
    out = run_compare(
        root / "fig5",
        root / "fig5_seed1",
        "--by",
        "agent.alpha",
        "--resamples",
        "200",
        "--out",
        tmp_path / "out",
    )
    assert out.returncode == 0, out.stderr
    assert "comparing 2 group(s): random [agent.alpha=1.0] (6 seeds)" in out.stdout
    table = pd.read_csv(tmp_path / "out" / "stats.csv")
    assert not table[table["table"] == "difference"]["paired"].any()
    with pytest.raises(ValueError, match="would pool runs that share seeds"):
        compare.regroup([*groups, *compare.read_groups([root / "fig5"])[0]], ["method"])
    with pytest.raises(ValueError, match=r"would pool runs of world\.n_blocks"):
        compare.regroup(compare.read_groups([root / "fig5", root / "sweep"])[0], ["method"])
    refused = run_compare(root / "fig5", "--by", "nope", "--out", tmp_path / "x")
    assert refused.returncode == 2 and "--by ['nope'] is not allowed" in refused.stderr
    assert not (tmp_path / "x").exists()


def test_runs_of_different_code_are_named_and_refused_with_strict(
    root: Path, tmp_path: Path
) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    copy(root / "fig5", a)
    copy(root / "fig5_seed1", b)
    marker = json.loads((b / store.DONE).read_text())
    marker["code"] = {"commit": "f" * 40, "dirty": False, "stream": marker["code"]["stream"]}
    (b / store.DONE).write_text(json.dumps(marker))
    here = store.code_label(store.code_version())
    named = (
        f"runs of different code side by side: {here}, stream {constants.STREAM}: {a}; "
        f"fffffffff, stream {constants.STREAM}: {b}"
    )
    strict = run_compare(a, b, "--resamples", "300", "--strict", "--out", tmp_path / "strict")
    assert strict.returncode == 2
    assert f"error: {named}; refused (--strict)" in strict.stderr
    assert not (tmp_path / "strict").exists()
    warned = run_compare(a, b, "--resamples", "300", "--out", tmp_path / "warned")
    assert warned.returncode == 0, warned.stderr
    assert f"warning: {named} (--strict refuses them)" in warned.stderr
    store.verify(tmp_path / "warned")


def test_out_into_a_fig5_run_advises_another_out(root: Path, tmp_path: Path) -> None:
    taken = tmp_path / "fig5"
    copy(root / "fig5", taken)
    before = {path: path.read_bytes() for path in taken.rglob("*")}
    done = run_compare(root / "fig5_seed1", "--resamples", "300", "--out", taken)
    assert done.returncode == 2
    assert f"{taken} holds a finished run of another config" in done.stderr
    assert "choose another output directory (--out ANOTHER_DIR) to keep both" in done.stderr
    assert "hydra." not in done.stderr  # compare takes no Hydra override
    assert {path: path.read_bytes() for path in taken.rglob("*")} == before


def test_play_groups_are_named_by_what_differs_the_ideal_arm_by_its_default(tmp_path):
    """Play populations of three arms side by side: each group is named by the config keys
    that differ, `robot.arm=ideal` where the identity leaves the arm out at its default."""
    play = []
    for name, robot, area in (
        ("ideal", {"kind": "sim"}, [0.14, 0.1]),
        ("katana", {"kind": "sim", "arm": "katana"}, [0.14, 0.1]),
        ("so101", {"kind": "sim", "arm": "so101"}, [0.13, 0.06]),
    ):
        for seed in (0, 1):
            run_dir = tmp_path / name / str(seed)
            run_dir.mkdir(parents=True)
            pd.DataFrame({"step": [0, 1], "state": [0, seed]}).to_parquet(
                run_dir / "interactions.parquet"
            )
            config = {"seed": seed, "method": "curiosity", "robot": robot, "play_area": area}
            play.append((run_dir, {"config": config}))
    groups, _ = compare._play_groups(play)
    assert [g.label for g in groups] == [
        "robot curiosity [robot.arm=ideal play_area=[0.14,0.1]]",
        "robot curiosity [robot.arm=katana play_area=[0.14,0.1]]",
        "robot curiosity [robot.arm=so101 play_area=[0.13,0.06]]",
    ]
    assert [g.seeds.tolist() for g in groups] == [[0, 1]] * 3
