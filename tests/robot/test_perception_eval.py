"""The perception evaluation's entry point, end to end (jaxcur-perception-eval)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from jaxcur.io import store
from tests import entry

ROOT = Path(__file__).resolve().parents[2]
KEYS = {
    "scenes",
    "detection_recall",
    "false_detections",
    "centroid_err_px_max",
    "angle_err_deg_max",
    "calib_err_mm_max",
    "ms_per_frame_median",
}


def perception_eval(*overrides: str) -> entry.Done:
    """jaxcur-perception-eval in this process (`tests.entry`)."""
    return entry.run("perception_eval", *overrides, env={"HYDRA_FULL_ERROR": "1"}, cwd=ROOT)


@pytest.mark.parametrize("noise", ["false", "true"])
def test_prints_a_table_and_a_json_summary_last(tmp_path: Path, noise: str) -> None:
    done = perception_eval("scenes=3", f"noise={noise}", f"hydra.run.dir={tmp_path}")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    summary = json.loads(lines[-1])
    assert set(summary) >= KEYS
    assert summary["scenes"] == 3 and summary["noise"] == (noise == "true")
    assert summary["detection_recall"] == 1.0
    assert summary["false_detections"] == 0
    assert summary["centroid_err_px_max"] < 2.0
    assert summary["angle_err_deg_max"] < 5.0
    assert summary["calib_err_mm_max"] < 2.0
    # a time is the benchmark's to report (docs/performance.md), not a test's to bound
    assert 0 < summary["ms_per_frame_median"] < float("inf")
    header = next(line for line in lines if line.split()[:2] == ["scene", "layout"])
    assert lines.index(header) + 4 == len(lines) - 1  # one row per scene, then the JSON
    assert sorted(p.name for p in tmp_path.iterdir()) == ["DONE.json", "scenes.csv", "summary.json"]
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    store.verify(tmp_path)


@pytest.mark.parametrize(
    ("override", "named"),
    [
        ("scenes=0", "scenes=0"),
        ("perception.rules.red.L=[9,3]", "perception.rules.red.L=[9, 3]"),
    ],
)
def test_bad_value_exits_2_naming_it(tmp_path: Path, override: str, named: str) -> None:
    done = perception_eval(override, f"hydra.run.dir={tmp_path}")
    assert done.returncode == 2
    assert named in done.stdout + done.stderr


@pytest.mark.parametrize(
    ("override", "named"),
    [("scenes=abc", "full_key: scenes"), ("perception.min_aera=3", "min_aera")],
)
def test_wrong_type_or_unknown_key_is_rejected_at_compose(
    tmp_path: Path, override: str, named: str
) -> None:
    done = perception_eval(override, f"hydra.run.dir={tmp_path}")
    assert done.returncode == 1
    assert named in done.stdout + done.stderr
