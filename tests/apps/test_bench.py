"""`jaxcur-bench quick=true` runs and its last line is the JSON summary; a bad setting
stops it before any work, naming the key, the value and what is allowed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests import entry

ROOT = Path(__file__).resolve().parents[2]


def bench(*overrides: str) -> entry.Done:
    """jaxcur-bench in this process (`tests.entry`); its cases and its job still run in
    processes of their own, as `jaxcur.analysis.benchmark` starts them."""
    return entry.run("bench", *overrides, cwd=ROOT)


@pytest.mark.slow  # about 100 s: its cases and its job run in fresh processes by design
def test_quick_bench_prints_a_json_summary(tmp_path: Path) -> None:
    done = bench("quick=true", f"hydra.run.dir={tmp_path}")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["method"] == "curiosity" and summary["seeds"] == 64 and summary["steps"] == 100
    for key in ("seed_steps_per_s", "reference_seed_steps_per_s", "speedup", "compile_s"):
        assert summary[key] > 0, key
    ratio = summary["seed_steps_per_s"] / summary["reference_seed_steps_per_s"]
    assert abs(summary["speedup"] - ratio) < 1e-2 * ratio
    assert summary["peak_rss_mb"] > 50
    assert 0 < summary["check_share"] < 1  # the numerics checks' share of a checked run
    assert "| curiosity | 64 | 100 |" in done.stdout and "% |" in done.stdout
    # the batched NumPy peer at the same seeds, and the ratio to it
    assert summary["peer_seed_steps_per_s"] > 0
    ratio = summary["seed_steps_per_s"] / summary["peer_seed_steps_per_s"]
    assert abs(summary["vs_peer"] - ratio) < 1e-2 * ratio
    # the (quick-sized) job end to end: cold, then warm from the cache the cold run filled
    assert summary["job_cold_s"] > 0 and summary["job_warm_s"] > 0
    assert summary["job_peak_rss_mb"] > 50 and summary["job_cache_mb"] > 0
    assert "| jaxcur-fig5 seeds=20 steps=100 methods=[curiosity] |" in done.stdout
    stored = json.loads((tmp_path / "bench.json").read_text())
    assert stored["cases"][0]["seeds"] == 64 and stored["job"]["job_cold_s"] > 0


def test_bad_bench_setting_is_rejected(tmp_path: Path) -> None:
    done = bench("seeds=[0]", f"hydra.run.dir={tmp_path}")
    assert done.returncode == 2
    assert "seeds=[0]" in done.stdout + done.stderr


@pytest.mark.parametrize(
    ("override", "named"),
    [
        ("quick=maybe", "quick='maybe' is not allowed: expected true or false"),
        ("quick=yes", "quick='yes'"),  # exactly true/false: no yes/on/1 spellings
        ("methods=[]", "methods=[] is not allowed: expected a non-empty list"),
        ("methods=[curiosity,greedy]", "methods='greedy'"),
        ("methods=[random,random]", "expected each method at most once"),
        ("seeds=[]", "seeds=[] is not allowed"),
        ("+foo=1", "unknown config key 'foo'"),  # `+` gets past Hydra's schema check
    ],
)
def test_bad_value_exits_2_naming_it(tmp_path: Path, override: str, named: str) -> None:
    done = bench(override, f"hydra.run.dir={tmp_path}")
    output = done.stdout + done.stderr
    assert done.returncode == 2, output
    assert named in output
    assert "Traceback" not in output
    assert not (tmp_path / "bench.json").exists()


@pytest.mark.parametrize(
    ("override", "named"),
    [("foo=1", "Key 'foo' not in 'BenchConfig'"), ("steps=abc", "full_key: steps")],
)
def test_wrong_type_or_unknown_key_is_rejected_at_compose(
    tmp_path: Path, override: str, named: str
) -> None:
    done = bench(override, f"hydra.run.dir={tmp_path}")
    output = done.stdout + done.stderr
    assert done.returncode == 1, output
    assert named in output
    assert "Traceback" not in output
    assert not (tmp_path / "bench.json").exists()


@pytest.mark.slow  # about 40 s: each case is measured in a fresh process by design
def test_bench_measures_any_signal_against_curiosity() -> None:
    """A plug-in signal is benchmarked like a built-in (no NumPy reference: shown as —), in
    the one program of the benchmark's methods (`shared`, as a job of them runs), and each
    case's throughput is given relative to curiosity's at the same seed count."""
    from jaxcur.analysis import benchmark

    measured = benchmark.run(
        methods=["curiosity", "surprise"],
        seeds=[8],
        steps=20,
        dtype="float32",
        repeats=1,
        reference_steps=20,
        devices=None,
        plugins=["tests.plugins.surprise"],
        peer_steps=10,
        job=False,
        log=lambda line: None,
    )
    assert measured["job"] is None
    rows = measured["cases"]
    curiosity, surprise = rows
    assert surprise["method"] == "surprise" and surprise["reference_seed_steps_per_s"] is None
    assert surprise["speedup"] is None and curiosity["speedup"] > 0
    assert surprise["peer_seed_steps_per_s"] is None and curiosity["vs_peer"] > 0
    assert curiosity["vs_curiosity"] == 1.0
    for row in rows:  # both ran the program of both methods
        assert row["program_methods"] == 2
        assert row["compile_per_method_s"] == row["compile_s"] / 2
    ratio = surprise["seed_steps_per_s"] / curiosity["seed_steps_per_s"]
    assert surprise["vs_curiosity"] == ratio
    table = benchmark.table(rows)
    assert "| surprise | 8 | 20 |" in table and "| — | — | — | — |" in table
