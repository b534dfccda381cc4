"""The robot run's report (paper §IV-B): Figs. 6 and 7 and the summary numbers.

Everything is read from the play loop's interaction log (`interactions.parquet`, one row per
interaction, ordered by `step`; its schema is `jaxcur.robot.log`), so a report can be
redrawn from any run, finished or not.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from jaxcur.analysis import frames, plots, stats
from jaxcur.io import files
from jaxcur.robot.log import ACTIONS, HEIGHTS, columns

METHOD = "curiosity"


def _table(log: pd.DataFrame, columns: list[str]) -> pd.DataFrame:
    """`log` sorted by step, after checking it has `columns` and no repeated step."""
    missing = [name for name in ["step", *columns] if name not in log.columns]
    if missing:
        raise ValueError(f"the interaction log lacks the columns {missing}")
    repeated = log["step"][log["step"].duplicated()].unique().tolist()
    if repeated:
        raise ValueError(f"the interaction log repeats the steps {repeated}")
    return log.sort_values("step", kind="stable").reset_index(drop=True)


def _plain(value: Any) -> Any:
    """`value` with NumPy scalars unboxed, tuples as lists, and NaN or infinity as None."""
    if isinstance(value, Mapping):
        return {str(key): _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _mean(values: np.ndarray) -> float | None:
    """The mean of the finite entries; None if there are none."""
    values = np.asarray(values, dtype=np.float64)
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else None


def trace_frame(log: pd.DataFrame, seed: int) -> pd.DataFrame:
    """The long table `plots.fig7` draws (paper Fig. 7), from the log's lp_/p_ columns.

    Returns:
      Columns method ("curiosity"), seed, step, height, action, learning_progress (as planned
      on at the step) and p_stable (after the step's update); one row per (step, height,
      action), ordered so.
    """
    log = _table(log, [*columns("lp"), *columns("p")])
    n_steps, n_pairs = len(log), len(HEIGHTS) * len(ACTIONS)
    return pd.DataFrame(
        {
            "method": frames.method_column(METHOD, n_steps * n_pairs),
            "seed": np.full(n_steps * n_pairs, seed, np.int32),
            "step": np.repeat(log["step"].to_numpy(np.int32), n_pairs),
            "height": np.tile(np.repeat(np.asarray(HEIGHTS, np.int32), len(ACTIONS)), n_steps),
            "action": np.tile(np.asarray(ACTIONS, np.int32), n_steps * len(HEIGHTS)),
            "learning_progress": log[columns("lp")].to_numpy(np.float64).reshape(-1),
            "p_stable": log[columns("p")].to_numpy(np.float64).reshape(-1),
        }
    )


def progress_figure(log: pd.DataFrame, seed: int) -> Figure:
    """Paper Fig. 7: learning progress (left) and P(stable) (right) per action, heights 1, 2."""
    return plots.fig7(trace_frame(log, seed), METHOD, seed, heights=(1, 2))


def _shares(log: pd.DataFrame, window: int) -> pd.DataFrame:
    """Centred rolling share of placements at each height: columns step, h0, h1, h2."""
    metrics = pd.DataFrame({"method": METHOD, "step": log["step"], "state": log["state"]})
    return stats.stage_shares(metrics, n_blocks=len(HEIGHTS), window=window)


def stages_figure(log: pd.DataFrame, window: int = 15) -> Figure:
    """Paper Fig. 6, developmental stages: floor first, then height one, then height two.

    Top: the height placed upon at each interaction, marked by outcome (two lines: stable,
    falling). Bottom: the centred rolling share (over `window` interactions) of placements at
    each height (one line a height).
    """
    log = _table(log, ["state", "stable"])
    if log.empty:
        raise ValueError("the interaction log has no rows to plot")
    steps, states = log["step"].to_numpy(), log["state"].to_numpy()
    stable = log["stable"].to_numpy(bool)
    shares = _shares(log, window)
    fig, (top, bottom) = plt.subplots(
        2, 1, figsize=(9, 6), sharex=True, constrained_layout=True, height_ratios=(1, 1.4)
    )
    top.plot(steps[stable], states[stable], "o", color="tab:green", label="stable")
    top.plot(steps[~stable], states[~stable], "x", color="tab:red", label="falling")
    top.set_yticks(HEIGHTS)
    top.set_ylim(min(HEIGHTS) - 0.4, max(HEIGHTS) + 0.4)
    top.set_ylabel("height placed upon")
    top.set_title("Developmental stages of the curious robot arm (paper Fig. 6)")
    top.legend(loc="upper left", fontsize="small")
    colors = plt.get_cmap("viridis")([h / (len(HEIGHTS) - 1) for h in HEIGHTS])
    for height, color in zip(HEIGHTS, colors, strict=True):
        bottom.plot(shares["step"], shares[f"h{height}"], color=color, label=f"height {height}")
    bottom.set_ylim(-0.02, 1.02)
    bottom.set_xlabel("interaction")
    bottom.set_ylabel(f"share of placements\n(centred, {window} interactions)")
    bottom.legend(loc="center left", fontsize="small", title="placed upon")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    return fig


def _first_step_over_half(steps: pd.Series, share: pd.Series) -> int | None:
    # A sum of rolling shares can overshoot an exact 0.5 by rounding; that is not "exceeds".
    over = (share > 0.5 + 1e-9).to_numpy()
    return int(steps.to_numpy()[over][0]) if over.any() else None


def stage_summary(log: pd.DataFrame, window: int = 15) -> dict[str, Any]:
    """The numbers behind paper Figs. 6 and 7, for the report.

    Returns (JSON-serialisable; None where there is nothing to measure):
      per_height: {"0".."2": {count, stable, stable_rate}} (stable placements / attempts);
      thirds: per third of the run (by interactions), its first and last step, interactions,
        share_height_ge1 and share_height_2 (shares of placements at those heights);
      first_step_height_ge1, first_step_height_2: the first step where the centred rolling
        share (Fig. 6, bottom) at height >= 1, or at height 2, exceeds 0.5;
      learning_progress: {"1", "2": {first_fifth, last_fifth}}: mean learning progress over
        the actions and interactions of the run's first and last fifth (Fig. 7, left).
    """
    log = _table(log, ["state", "stable", *columns("lp", (1, 2))])
    states, stable = log["state"].to_numpy(), log["stable"].to_numpy(bool)
    per_height = {}
    for height in HEIGHTS:
        count, n_stable = int((states == height).sum()), int(stable[states == height].sum())
        per_height[str(height)] = {
            "count": count,
            "stable": n_stable,
            "stable_rate": n_stable / count if count else None,
        }
    thirds = []
    for rows in np.array_split(np.arange(len(log)), 3):
        at, steps = states[rows], log["step"].to_numpy()[rows]
        thirds.append(
            {
                "steps": [int(steps[0]), int(steps[-1])] if len(rows) else None,
                "interactions": len(rows),
                "share_height_ge1": _mean(at >= 1),
                "share_height_2": _mean(at == 2),
            }
        )
    first_ge1 = first_2 = None
    if len(log):
        shares = _shares(log, window)
        first_ge1 = _first_step_over_half(shares["step"], shares["h1"] + shares["h2"])
        first_2 = _first_step_over_half(shares["step"], shares["h2"])
    fifths = np.array_split(np.arange(len(log)), 5)
    progress = {
        str(height): {
            "first_fifth": _mean(log[columns("lp", (height,))].to_numpy()[fifths[0]]),
            "last_fifth": _mean(log[columns("lp", (height,))].to_numpy()[fifths[-1]]),
        }
        for height in (1, 2)
    }
    return _plain(
        {
            "window": window,
            "per_height": per_height,
            "thirds": thirds,
            "first_step_height_ge1": first_ge1,
            "first_step_height_2": first_2,
            "learning_progress": progress,
        }
    )


def _events(log: pd.DataFrame, column: str, fields: tuple[str, ...]) -> list[dict[str, Any]]:
    """The JSON event lists of `column` (interventions or faults), joined over the steps.

    Raises:
      ValueError: a cell is not a JSON list of objects with `fields`, or its length differs
        from the step's `n_{column}`, naming the step.
    """
    events = []
    for step, text, count in zip(log["step"], log[column], log[f"n_{column}"], strict=True):
        empty = text is None or text == "" or (isinstance(text, float) and math.isnan(text))
        try:
            listed = [] if empty else json.loads(text)
        except (TypeError, json.JSONDecodeError):
            listed = None
        if not isinstance(listed, list) or not all(
            isinstance(event, dict) and all(field in event for field in fields) for event in listed
        ):
            raise ValueError(
                f"step {step}: {column} must be a JSON list of objects with {list(fields)}; "
                f"got {text!r}"
            )
        if len(listed) != count:
            raise ValueError(f"step {step}: n_{column}={count} but {column} lists {len(listed)}")
        events += listed
    return events


def _by(events: list[dict[str, Any]], field: str) -> dict[str, int]:
    return dict(sorted(Counter(str(event[field]) for event in events).items()))


def injected_counts(log: pd.DataFrame) -> dict[str, int]:
    """The faults the injector armed (the log's `injected` column), as counts by kind.

    A knock that found no clear spot is logged with `skipped` and left out: nothing moved.
    """
    counts: Counter[str] = Counter()
    for text in _table(log, ["injected"])["injected"]:
        event = json.loads(text) if isinstance(text, str) else None
        if event is not None and not event.get("skipped"):
            counts[str(event["kind"])] += 1
    return dict(sorted(counts.items()))


def summary(log: pd.DataFrame, faults_injected: Mapping[str, int] | None = None) -> dict[str, Any]:
    """The run's `summary.json`: outcomes, interventions, faults, timings and `stage_summary`.

    Args:
      log: the interaction log.
      faults_injected: faults a test harness injected, as counts by kind; reported beside
        the logged faults so the two can be compared.

    Returns:
      A JSON-serialisable dict (NaN as None): interactions, stable_rate per height,
      interventions {total, by_kind}, faults {total, by_kind, by_handling[, injected]},
      host_ms_median, wall_s_median, wall_s_total and stages (`stage_summary`).
    """
    columns = ["interventions", "n_interventions", "faults", "n_faults", "wall_s", "host_ms"]
    log = _table(log, columns)
    interventions = _events(log, "interventions", ("kind",))
    faults = _events(log, "faults", ("kind", "handling"))
    stages = stage_summary(log)
    fault_counts: dict[str, Any] = {
        "total": len(faults),
        "by_kind": _by(faults, "kind"),
        "by_handling": _by(faults, "handling"),
    }
    if faults_injected is not None:
        fault_counts["injected"] = {
            "total": sum(int(n) for n in faults_injected.values()),
            "by_kind": {str(kind): int(n) for kind, n in sorted(faults_injected.items())},
        }
    return _plain(
        {
            "interactions": len(log),
            "stable_rate": {h: row["stable_rate"] for h, row in stages["per_height"].items()},
            "interventions": {"total": len(interventions), "by_kind": _by(interventions, "kind")},
            "faults": fault_counts,
            "host_ms_median": _median(log["host_ms"]),
            "wall_s_median": _median(log["wall_s"]),
            "wall_s_total": float(log["wall_s"].sum()),
            "stages": stages,
        }
    )


def _median(values: pd.Series) -> float | None:
    median = values.astype(np.float64).median()
    return None if pd.isna(median) else float(median)


def write_report(
    run_dir: str | os.PathLike,
    log: pd.DataFrame,
    seed: int,
    faults_injected: Mapping[str, int] | None = None,
    path: Callable[[str], Path] | None = None,
) -> dict[str, Any]:
    """Writes fig6.png (`stages_figure`), fig7.png (`progress_figure`) and summary.json.

    Each file is written atomically. Returns the summary (`summary`).

    Args:
      path: the path of each output by name (default: under `run_dir`); a run's
        `jaxcur.io.store.Run.path`, which enters each into the run's manifest.
    """
    path = path or Path(run_dir).joinpath
    report = summary(log, faults_injected)
    plots.save_png(stages_figure(log), path("fig6.png"))
    plots.save_png(progress_figure(log, seed), path("fig7.png"))
    files.write_json(path("summary.json"), report)
    return report
