"""After an Optuna search: its best trials and the defaults run again on fresh seeds.

A search picks the trial with the lowest objective among many noisy estimates, so the
winner's own estimate is biased low (the winner's curse). `reevaluate` measures it: the top
`reeval.top_k` trials by their search objective and the search's defaults (its config
without the searched parameters) run again as fig5 runs of the same world, steps and seed
count on a fresh base seed (`reeval.seed`, default the search's seed + 1, or 0 after the
largest seed), into `<sweep dir>/reeval/<name>/`. `<sweep dir>/reeval/summary.csv` (printed
too) has, for each:
its search objective with its 95% bootstrap interval over the search's seeds, the same on
the fresh seeds, the curse (fresh − search: positive where the search's estimate was
optimistic), and the fresh difference to the defaults
(paired: the same fresh seeds and true models) with its interval. Called by
`launch.StudySummary` at the end of a search.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import pandas as pd

from jaxcur.config import ExperimentConfig, Fig5Config, from_mapping
from jaxcur.core.checks import SEEDS
from jaxcur.io import store

REEVAL = "reeval"  # the folder under the sweep directory that gets the fresh runs
PARAMS = ("agent.alpha", "agent.gamma", "agent.transition_lr")  # what the search may set


def trials(sweep_dir: Path, config: Fig5Config) -> list[dict[str, Any]]:
    """The search's finished trials (its numbered job directories), each with its number,
    run directory, ExperimentConfig and objective over its own seeds (mean, 95% interval)."""
    from jaxcur.apps.fig5 import Objective

    objective = Objective.of(config)
    found = []
    finished, _ = store.finished_runs(sweep_dir)
    for run_dir in finished:
        if run_dir.parent != sweep_dir or not run_dir.name.isdigit():
            continue
        manifest = store.verify(run_dir)
        if manifest.get("kind") != "fig5":
            continue
        plain = {k: v for k, v in manifest["config"].items() if k != "signal_sources"}
        experiment = from_mapping(ExperimentConfig, plain)
        found.append(
            {"trial": int(run_dir.name), "dir": run_dir, "config": experiment}
            | seed_values(run_dir, objective)
        )
    return sorted(found, key=lambda trial: (trial["mean"], trial["trial"]))


def seed_values(run_dir: Path, objective: Any) -> dict[str, Any]:
    """A run's objective per seed (its final distance, or area under the distance curve),
    with the mean and 95% bootstrap interval over its seeds."""
    import numpy as np

    from jaxcur.analysis import stats, sweep_tables

    rows = sweep_tables.run_summary(run_dir)
    rows = rows[rows["method"].astype(str) == objective.method].sort_values("seed")
    values = rows[objective.metric].to_numpy(np.float64)
    interval = stats.bootstrap([values], stats.mean)
    return {
        "values": values,
        "mean": float(interval.point),
        "lo": float(interval.lo),
        "hi": float(interval.hi),
    }


def reevaluate(sweep_dir: Path, config: Fig5Config) -> pd.DataFrame | None:
    """Runs the top trials and the defaults on fresh seeds; writes and prints the summary
    (see the module docstring). None where the search has no finished trial or top_k is 0."""
    import numpy as np

    from jaxcur.analysis import stats
    from jaxcur.apps.fig5 import Objective, run
    from jaxcur.io import files

    objective = Objective.of(config)
    found = trials(sweep_dir, config)
    if not found or config.reeval.top_k == 0:
        return None
    best = found[0]
    print(
        f"best trial {best['trial']}: {objective.metric} of {objective.method} "
        f"{best['mean']:.4g} [{best['lo']:.4g}, {best['hi']:.4g}] over its "
        f"{len(best['values'])} seeds ({describe(best['config'])})"
    )
    base = best["config"]
    seed = fresh_seed(config)
    defaults = dataclasses.replace(base, agent=config.experiment.agent)
    picks = [(f"trial{t['trial']}", t) for t in found[: config.reeval.top_k]]
    fresh = {}
    for name, experiment in [*((n, t["config"]) for n, t in picks), ("defaults", defaults)]:
        out = sweep_dir / REEVAL / name
        again = dataclasses.replace(experiment, seed=seed)
        print(f"re-evaluating {name} ({describe(experiment)}) on fresh seeds: seed={seed}")
        run(again, out, progress=False)
        fresh[name] = seed_values(out, objective)
    rows = []
    for name, searched in [*picks, ("defaults", None)]:
        now = fresh[name]
        diff = stats.difference(now["values"], fresh["defaults"]["values"], paired=True)
        experiment = searched["config"] if searched else defaults
        row: dict[str, Any] = {"name": name, "trial": searched["trial"] if searched else None}
        row |= searched_values(experiment)
        row |= {
            "search_mean": searched["mean"] if searched else np.nan,
            "search_lo": searched["lo"] if searched else np.nan,
            "search_hi": searched["hi"] if searched else np.nan,
            "fresh_mean": now["mean"],
            "fresh_lo": now["lo"],
            "fresh_hi": now["hi"],
            "curse": now["mean"] - searched["mean"] if searched else np.nan,
            "vs_defaults": float(diff.point),
            "vs_defaults_lo": float(diff.lo),
            "vs_defaults_hi": float(diff.hi),
        }
        rows.append(row)
    table = pd.DataFrame(rows)
    path = sweep_dir / REEVAL / "summary.csv"
    files.write_atomic(path, lambda tmp: table.to_csv(tmp, index=False))
    print(f"on fresh seeds ({objective.metric} of {objective.method}, mean [95% interval]):")
    for row in rows:
        search = (
            f"search {row['search_mean']:.4g} [{row['search_lo']:.4g}, {row['search_hi']:.4g}], "
            if row["trial"] is not None
            else ""
        )
        curse = f", curse {row['curse']:+.4g}" if row["trial"] is not None else ""
        versus = (
            f"; − defaults {row['vs_defaults']:+.4g} [{row['vs_defaults_lo']:+.4g}, "
            f"{row['vs_defaults_hi']:+.4g}] (paired)"
            if row["name"] != "defaults"
            else ""
        )
        named = spelled({key: row[key] for key in PARAMS})
        print(
            f"  {row['name']} ({named}): {search}fresh {row['fresh_mean']:.4g} "
            f"[{row['fresh_lo']:.4g}, {row['fresh_hi']:.4g}]{curse}{versus}"
        )
    print(f"wrote {path}")
    return table


def fresh_seed(config: Fig5Config) -> int:
    """The base seed of the re-evaluation: `reeval.seed`, or the search's seed + 1 (0 after
    the largest seed, so it stays one `jax.random.key` holds)."""
    return (config.seed + 1) % SEEDS if config.reeval.seed is None else config.reeval.seed


def searched_values(experiment: ExperimentConfig) -> dict[str, Any]:
    """The values of the parameters a search may set (PARAMS) in a run's config."""
    from jaxcur.analysis.runs import flatten

    params = flatten(dataclasses.asdict(experiment.agent), "agent.")
    return {key: params[key] for key in PARAMS}


def spelled(values: dict[str, Any]) -> str:
    """'agent.alpha=1.0 agent.gamma=0.9 agent.transition_lr=null', as overrides spell them."""
    from jaxcur.analysis.runs import spell

    return " ".join(f"{key}={spell(value)}" for key, value in values.items())


def describe(experiment: ExperimentConfig) -> str:
    """The searched parameters of a run, as overrides spell them."""
    return spelled(searched_values(experiment))


def job_config(config: Any) -> Fig5Config:
    """The search's Fig5Config from the multirun's composed config (Hydra's node left out)."""
    from omegaconf import OmegaConf

    raw = {
        key: OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value
        for key, value in config.items()
        if key not in ("hydra", "cores")  # cores placed the search's jobs, maybe on other hosts
    }
    return from_mapping(Fig5Config, json.loads(json.dumps(raw)))
