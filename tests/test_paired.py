"""Paired differences between the methods of one run (results.paired_frame, paired.py)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jaxcur import results, store
from jaxcur.results import Z_95

ROOT = Path(__file__).resolve().parents[1]
SEEDS, STEPS = 40, 30


def synthetic(shift: float = 0.0) -> pd.DataFrame:
    """Two methods on the same seeds: a seed effect both share, plus method noise; `b` is
    behind early and ahead late."""
    rng = np.random.default_rng(0)
    seed_effect = rng.normal(0, 5, (SEEDS, 1))
    steps = np.arange(1, STEPS + 1)
    rows = []
    for method, trend in (("a", 10 - 0.2 * steps), ("b", 10 - 0.4 * steps + 2 + shift)):
        values = seed_effect + trend + rng.normal(0, 0.3, (SEEDS, STEPS))
        for seed in range(SEEDS):
            rows.append(
                pd.DataFrame(
                    {
                        "method": method,
                        "seed": seed,
                        "step": steps,
                        "distance": values[seed],
                        "margin_error": 2 * values[seed],
                    }
                )
            )
    return pd.concat(rows, ignore_index=True).sample(frac=1.0, random_state=1)  # any row order


def test_paired_frame_matches_a_plain_computation() -> None:
    metrics = synthetic()
    paired = results.paired_frame(metrics, "b", "a", "distance")
    for step in (1, 15, 30):
        at = metrics[metrics["step"] == step]
        a = at[at["method"] == "a"].sort_values("seed")["distance"].to_numpy()
        b = at[at["method"] == "b"].sort_values("seed")["distance"].to_numpy()
        diff = b - a
        half = Z_95 * np.std(diff, ddof=1) / np.sqrt(len(diff))
        row = paired[paired["step"] == step].iloc[0]
        np.testing.assert_allclose(
            [row["mean"], row["lo"], row["hi"]],
            [diff.mean(), diff.mean() - half, diff.mean() + half],
        )
        assert row["n_seeds"] == SEEDS
    # the shared seed effect cancels: the paired interval is far narrower than the curves'
    curves_half = Z_95 * 5 / np.sqrt(SEEDS)
    assert (paired["hi"] - paired["lo"]).max() < curves_half / 4


def test_paired_frame_refuses_mismatched_methods() -> None:
    metrics = synthetic()
    with pytest.raises(ValueError, match="no rows of method 'c'"):
        results.paired_frame(metrics, "c", "a", "distance")
    fewer = metrics[~((metrics["method"] == "a") & (metrics["seed"] == 3))]
    with pytest.raises(ValueError, match="do not cover the same seeds and steps"):
        results.paired_frame(fewer, "b", "a", "distance")


def _write_run(out: Path, metrics: pd.DataFrame) -> Path:
    writer = store.begin(out, store.identity("fig5", {"methods": ["a", "b"]}))
    writer.write("metrics.parquet", metrics.to_parquet)
    writer.finish()
    return out


def _paired(*args: str) -> subprocess.CompletedProcess:
    command = [sys.executable, str(ROOT / "experiments" / "paired.py"), *args]
    return subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=300)


def test_paired_cli_reports_the_crossover_and_enters_its_outputs(tmp_path: Path) -> None:
    run = _write_run(tmp_path / "run", synthetic())
    done = _paired(str(run), "--method", "b", "--baseline", "a", "--until", "20")
    assert done.returncode == 0, done.stderr
    # b - a = 2 - 0.2 step: a ahead (b - a > 0) through step 9, b ahead from step 11
    assert "a ahead (mean) at 9 of steps 1..20, the last at step 9" in done.stdout
    takeover = re.search(
        r"distance:.*?b significantly ahead at every step from step (\d+)", done.stdout, re.S
    )
    assert takeover and 10 <= int(takeover.group(1)) <= 13, done.stdout
    table = pd.read_csv(run / "paired.csv")
    assert set(table["metric"]) == {"distance", "margin_error"} and len(table) == 2 * STEPS
    marker = store.verify(run)
    assert {"paired.csv", "paired.png"} <= set(marker["files"])


def test_paired_cli_reads_finished_runs_only(tmp_path: Path) -> None:
    writer = store.begin(tmp_path / "run", store.identity("fig5", {"methods": ["a", "b"]}))
    writer.write("metrics.parquet", synthetic().to_parquet)
    done = _paired(str(tmp_path / "run"), "--method", "b", "--baseline", "a")
    assert done.returncode == 2 and "finished runs only" in done.stderr
    assert not (tmp_path / "run" / "paired.csv").exists()
