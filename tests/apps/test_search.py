"""The Optuna search (configs/search.yaml): objectives returned, failed trials recorded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest
import yaml

from tests.apps.test_trust import script

TINY = ("seeds=3", "steps=20", "world.n_blocks=3", "chunk=10")  # test_trust's: shared programs


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 5-trial study whose alpha choices include one the config refuses. The sampler is
    seeded (configs/search.yaml), so the draws are fixed: trial 3 draws it and fails."""
    root = tmp_path_factory.mktemp("search")
    done = script(
        "fig5",
        "--config-name=search",
        "-m",
        *TINY,
        "hydra.sweeper.n_trials=5",
        "agent.alpha=choice(1e-46,2.0)",
        f"hydra.sweep.dir={root}",
    )
    assert done.returncode == 0, done.stderr
    assert "recorded as failed trials of the study; the search went on" in done.stderr
    (root / "search.out").write_text(done.stdout)  # read by the re-evaluation's test
    return root


def test_the_study_is_stored_with_its_best_parameters(study_dir: Path) -> None:
    study = optuna.load_study(study_name="search", storage=f"sqlite:///{study_dir / 'study.db'}")
    states = [trial.state for trial in study.trials]
    assert len(states) == 5
    failed = [t for t in study.trials if t.state == optuna.trial.TrialState.FAIL]
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert failed and all(t.params["agent.alpha"] == 1e-46 for t in failed)
    assert len(failed) + len(complete) == 5
    # the study went on after the failure: a later trial completed
    assert max(t.number for t in complete) > min(t.number for t in failed)
    best = yaml.safe_load((study_dir / "optimization_results.yaml").read_text())
    assert best["best_value"] == pytest.approx(min(t.value for t in complete))
    assert best["best_params"] == study.best_trial.params
    # each complete trial's value is its run's objective: the mean final distance over seeds
    for trial in complete:
        curves = pd.read_csv(study_dir / str(trial.number) / "curves.csv")
        final = curves[curves["step"] == 20]["distance_mean"].iloc[0]
        assert trial.value == pytest.approx(final)
        metrics = pd.read_parquet(study_dir / str(trial.number) / "metrics.parquet")
        seeds = metrics[metrics["step"] == 20]["distance"].to_numpy(np.float64)
        assert trial.value == pytest.approx(seeds.mean(), rel=1e-6)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("objective.metric=speed", "objective.metric='speed' is not allowed"),
        ("objective.method=kl", "objective.method='kl' is not allowed"),
    ],
)
def test_a_bad_objective_is_refused_before_any_work(
    override: str, message: str, tmp_path: Path
) -> None:
    done = script("fig5", *TINY, "methods=[curiosity]", override, f"hydra.run.dir={tmp_path}")
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert not any(tmp_path.iterdir())


def test_the_area_objective_is_the_mean_of_the_seeds_areas(tmp_path: Path) -> None:
    from jaxcur.apps.fig5 import Objective
    from jaxcur.config import Fig5Config, ObjectiveConfig
    from jaxcur.core.checks import ConfigError

    done = script("fig5", *TINY, "methods=[random,curiosity]", f"hydra.run.dir={tmp_path}")
    assert done.returncode == 0, done.stderr
    curves = pd.read_csv(tmp_path / "curves.csv")
    metrics = pd.read_parquet(tmp_path / "metrics.parquet")
    rows = metrics[metrics["method"] == "random"].sort_values(["seed", "step"])
    by_seed = rows.pivot(index="seed", columns="step", values="distance").to_numpy(np.float64)
    area = np.trapezoid(by_seed, np.arange(1, 21), axis=1).mean()
    auc = ObjectiveConfig(metric="distance_auc", method="random")
    objective = Objective.of(Fig5Config(methods=("random", "curiosity"), objective=auc))
    assert objective == Objective("distance_auc", "random")
    assert objective.value(curves) == pytest.approx(area, rel=1e-5)
    final = curves[(curves["method"] == "curiosity") & (curves["step"] == 20)]["distance_mean"]
    # objective.method null, several methods: the one the figures show (curiosity if run)
    default = Objective.of(Fig5Config(methods=("random", "curiosity")))
    assert default == Objective("final_distance", "curiosity")
    assert default.value(curves) == pytest.approx(float(final.iloc[0]))
    assert Objective.of(Fig5Config(methods=("random",))).method == "random"
    with pytest.raises(ConfigError, match=r"objective\.method='kl' is not allowed"):
        Fig5Config(methods=("random",), objective=ObjectiveConfig(method="kl"))


def test_the_top_trials_and_the_defaults_run_again_on_fresh_seeds(study_dir: Path) -> None:
    """The winner's curse measured: the 3 best trials by objective and the defaults, rerun
    as fig5 runs on base seed 1 (the search's is 0), each against the defaults, paired."""
    from jaxcur.io import store

    study = optuna.load_study(study_name="search", storage=f"sqlite:///{study_dir / 'study.db'}")
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    top = sorted(complete, key=lambda t: (t.value, t.number))[:3]
    summary = pd.read_csv(study_dir / "reeval" / "summary.csv")
    assert list(summary["name"]) == [*(f"trial{t.number}" for t in top), "defaults"]
    for trial, (_, row) in zip(top, summary.iterrows(), strict=False):
        assert row["search_mean"] == pytest.approx(trial.value, rel=1e-6)
        assert row["agent.alpha"] == pytest.approx(trial.params["agent.alpha"])
    defaults = summary.iloc[-1]
    assert (defaults["agent.alpha"], defaults["agent.gamma"]) == (1.0, 0.9)
    assert pd.isna(defaults["agent.transition_lr"]) and pd.isna(defaults["search_mean"])
    fresh = {}
    for name in summary["name"]:
        manifest = store.verify(study_dir / "reeval" / name)
        assert manifest["config"]["seed"] == 1 and manifest["config"]["seeds"] == 3
        metrics = pd.read_parquet(study_dir / "reeval" / name / "metrics.parquet")
        fresh[name] = metrics[metrics["step"] == 20].sort_values("seed")["distance"].to_numpy()
    for row in summary.itertuples():
        assert row.fresh_mean == pytest.approx(fresh[row.name].mean(), rel=1e-6)
        assert row.fresh_lo <= row.fresh_mean <= row.fresh_hi
        diff = (fresh[row.name] - fresh["defaults"]).mean()
        assert row.vs_defaults == pytest.approx(diff, rel=1e-6, abs=1e-9)
    curses = summary["fresh_mean"] - summary["search_mean"]
    np.testing.assert_allclose(summary["curse"][:3], curses[:3], rtol=1e-9)
    out = (study_dir / "search.out").read_text()
    best = summary.iloc[0]
    assert (
        f"best trial {top[0].number}: final_distance of curiosity {best['search_mean']:.4g} ["
        in out
    )
    assert "on fresh seeds (final_distance of curiosity" in out
