"""The robot report on constructed interaction logs: the Fig. 7 trace, Figs. 6 and 7 as
matplotlib objects, stage numbers by hand, the summary's counts, and the play video."""

import json
import math

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from jaxcur.robot.reporting.report import (
    injected_counts,
    progress_figure,
    stage_summary,
    stages_figure,
    summary,
    trace_frame,
    write_report,
)
from jaxcur.robot.reporting.video import VideoWriter

HEIGHTS, ACTIONS = range(3), range(6)
INTERVENTIONS = {5: [{"kind": "reset"}], 30: [{"kind": "reset"}, {"kind": "nudge", "x": 1}]}
FAULTS = {
    10: [{"kind": "grasp_miss", "handling": "retry"}],
    40: [
        {"kind": "camera_timeout", "handling": "retry"},
        {"kind": "grasp_miss", "handling": "restart"},
    ],
}


def make_log(states, stable, lp=None) -> pd.DataFrame:
    """A log in the play loop's schema; LP decays with the step unless `lp(step, h, a)` is given."""
    n = len(states)
    steps = np.arange(n)
    lp = lp or (lambda step, h, a: (h + 1) * (a + 1) * math.exp(-step / 10))
    columns = {
        "step": steps,
        "state": np.asarray(states, np.int64),
        "action": steps % 6,
        "rank": np.zeros(n, np.int64),
        "u": np.full(n, 320.0),
        "v": np.full(n, 240.0),
        "x": np.zeros(n),
        "y": np.zeros(n),
        "picked": ["red"] * n,
        "below": [None] * n,
        "prediction": np.full(n, 0.5),
        "stable": np.asarray(stable, bool),
        "next_state": np.asarray(states) + 1,
    }
    for h in HEIGHTS:
        for a in ACTIONS:
            columns[f"lp_h{h}_a{a}"] = [lp(s, h, a) for s in steps]
            columns[f"p_h{h}_a{a}"] = 0.5 + 0.05 * a - 0.1 * h + 0.001 * steps
    columns["interventions"] = [json.dumps(INTERVENTIONS.get(s, [])) for s in steps]
    columns["n_interventions"] = [len(INTERVENTIONS.get(s, [])) for s in steps]
    columns["faults"] = [json.dumps(FAULTS.get(s, [])) for s in steps]
    columns["n_faults"] = [len(FAULTS.get(s, [])) for s in steps]
    columns["wall_s"] = 10.0 + steps
    columns["host_ms"] = 50.0 + 2 * steps
    return pd.DataFrame(columns)


@pytest.fixture
def log() -> pd.DataFrame:
    """60 interactions: the floor, then height one, then height two."""
    states = [0] * 20 + [1] * 20 + [2] * 20
    stable = [True] * 20 + [s % 2 == 0 for s in range(20)] + [s % 4 == 0 for s in range(20)]
    return make_log(states, stable)


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plt.close("all")


def test_trace_frame_matches_the_columns(log):
    trace = trace_frame(log.sample(frac=1.0, random_state=0), seed=3)  # order is restored
    assert list(trace.columns) == [
        "method",
        "seed",
        "step",
        "height",
        "action",
        "learning_progress",
        "p_stable",
    ]
    assert len(trace) == 60 * 3 * 6
    assert set(trace["method"].astype(str)) == {"curiosity"}
    assert set(trace["seed"]) == {3}
    assert trace["step"].is_monotonic_increasing
    for row in trace.sample(25, random_state=1).itertuples():
        at = log.loc[log["step"] == row.step].iloc[0]
        assert row.learning_progress == at[f"lp_h{row.height}_a{row.action}"]
        assert row.p_stable == at[f"p_h{row.height}_a{row.action}"]
    lp = trace.pivot_table(index="step", columns=["height", "action"], values="learning_progress")
    np.testing.assert_array_equal(lp[(2, 5)].to_numpy(), log["lp_h2_a5"].to_numpy())


def test_trace_frame_names_missing_columns(log):
    with pytest.raises(ValueError, match="p_h1_a4"):
        trace_frame(log.drop(columns="p_h1_a4"), seed=0)


def test_progress_figure_is_fig7_at_heights_one_and_two(log):
    fig = progress_figure(log, seed=0)
    assert isinstance(fig, Figure)
    axes = fig.axes
    assert len(axes) == 4  # 2 heights x (learning progress, P(stable))
    assert [len(ax.lines) for ax in axes] == [6, 7, 6, 7]  # 6 actions; + the p = 0.5 line
    assert "height 1" in axes[0].get_title() and "height 2" in axes[2].get_title()
    np.testing.assert_allclose(axes[2].lines[5].get_ydata(), log["lp_h2_a5"])


def test_stages_figure_has_outcomes_on_top_and_shares_below(log):
    fig = stages_figure(log, window=1)
    assert isinstance(fig, Figure)
    top, bottom = fig.axes
    stable, falling = top.lines
    assert len(stable.get_xdata()) == int(log["stable"].sum())
    assert len(falling.get_xdata()) == int((~log["stable"]).sum())
    np.testing.assert_array_equal(falling.get_ydata(), log["state"][~log["stable"]])
    assert len(bottom.lines) == 3
    for height, line in enumerate(bottom.lines):  # window 1: the share is the indicator
        np.testing.assert_array_equal(line.get_ydata(), (log["state"] == height).astype(float))


def test_stage_summary_by_hand():
    states = [0, 0, 1, 0, 1, 2]
    stable = [True, True, False, True, True, False]
    log = make_log(states, stable, lp=lambda s, h, a: 10.0 * s + a if h == 1 else 100.0 + a)
    stages = stage_summary(log.iloc[::-1], window=3)
    assert stages["per_height"] == {
        "0": {"count": 3, "stable": 3, "stable_rate": 1.0},
        "1": {"count": 2, "stable": 1, "stable_rate": 0.5},
        "2": {"count": 1, "stable": 0, "stable_rate": 0.0},
    }
    assert stages["thirds"] == [
        {"steps": [0, 1], "interactions": 2, "share_height_ge1": 0.0, "share_height_2": 0.0},
        {"steps": [2, 3], "interactions": 2, "share_height_ge1": 0.5, "share_height_2": 0.0},
        {"steps": [4, 5], "interactions": 2, "share_height_ge1": 1.0, "share_height_2": 0.5},
    ]
    # Centred rolling share at height >= 1 over [0,0,1,0,1,1]: 0, 1/3, 1/3, 2/3, ...
    assert stages["first_step_height_ge1"] == 3
    # At height 2, over [0,0,0,0,0,1]: ..., 1/3, then exactly 1/2 at the end: never above.
    assert stages["first_step_height_2"] is None
    # Fifths of 6 rows: rows {0, 1} first, row {5} last; mean over actions 0..5 adds 2.5.
    assert stages["learning_progress"] == {
        "1": {"first_fifth": 7.5, "last_fifth": 52.5},
        "2": {"first_fifth": 102.5, "last_fifth": 102.5},
    }


def test_stage_summary_of_the_staged_run(log):
    stages = stage_summary(log)
    shares = [third["share_height_ge1"] for third in stages["thirds"]]
    assert shares[0] < 0.1 and shares[-1] == 1.0
    assert stages["first_step_height_ge1"] < stages["first_step_height_2"]
    for height in ("1", "2"):
        lp = stages["learning_progress"][height]
        assert lp["last_fifth"] < lp["first_fifth"]


def test_stage_summary_of_an_empty_log():
    stages = stage_summary(make_log([], []))
    assert stages["per_height"]["1"] == {"count": 0, "stable": 0, "stable_rate": None}
    assert stages["first_step_height_ge1"] is None
    assert stages["learning_progress"]["2"]["first_fifth"] is None
    json.dumps(stages, allow_nan=False)


def test_injected_counts_leave_out_skipped_knocks():
    events = [
        {"kind": "block_knocked", "block": "red", "to": [0.0, 0.1]},
        None,
        {"kind": "block_knocked", "block": "blue", "skipped": True},
        {"kind": "camera_fail"},
        {"kind": "block_knocked", "block": "green", "to": [0.1, 0.0]},
    ]
    log = pd.DataFrame({"step": [4, 0, 1, 2, 3], "injected": [json.dumps(e) for e in events]})
    assert injected_counts(log) == {"block_knocked": 2, "camera_fail": 1}
    with pytest.raises(ValueError, match="injected"):
        injected_counts(log.drop(columns="injected"))


def test_summary_counts_and_serialises(log):
    log.loc[7, "lp_h1_a3"] = np.nan  # a NaN in the log must not reach the JSON
    result = summary(log, faults_injected={"grasp_miss": np.int64(2), "camera_timeout": 1})
    assert json.loads(json.dumps(result, allow_nan=False)) == result
    assert result["interactions"] == 60
    assert result["stable_rate"] == {"0": 1.0, "1": 0.5, "2": 0.25}
    assert result["interventions"] == {"total": 3, "by_kind": {"nudge": 1, "reset": 2}}
    assert result["faults"] == {
        "total": 3,
        "by_kind": {"camera_timeout": 1, "grasp_miss": 2},
        "by_handling": {"restart": 1, "retry": 2},
        "injected": {"total": 3, "by_kind": {"camera_timeout": 1, "grasp_miss": 2}},
    }
    assert result["host_ms_median"] == pytest.approx(50.0 + 2 * 29.5)
    assert result["wall_s_median"] == pytest.approx(10.0 + 29.5)
    assert result["stages"] == stage_summary(log)
    assert "injected" not in summary(log)["faults"]


def test_summary_rejects_inconsistent_event_lists(log):
    log.loc[10, "n_faults"] = 2
    with pytest.raises(ValueError, match="step 10: n_faults=2"):
        summary(log)
    log.loc[10, "n_faults"] = 1
    log.loc[10, "faults"] = json.dumps([{"kind": "grasp_miss"}])  # no "handling"
    with pytest.raises(ValueError, match="step 10"):
        summary(log)


def test_write_report_writes_the_files_atomically(tmp_path, log):
    log.to_parquet(tmp_path / "interactions.parquet")  # as the play loop leaves it
    log = pd.read_parquet(tmp_path / "interactions.parquet")
    result = write_report(tmp_path / "run", log, seed=0)
    files = sorted(path.name for path in (tmp_path / "run").iterdir())
    assert files == ["fig6.png", "fig7.png", "summary.json"]  # no temporary file left
    assert json.loads((tmp_path / "run" / "summary.json").read_text()) == result
    for name in ("fig6.png", "fig7.png"):
        assert (tmp_path / "run" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plt.get_fignums() == []  # the figures are closed


COLORS = [(255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 0), (40, 120, 200)]  # RGB


def read_video(path):
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    capture.release()
    return frames


@pytest.mark.parametrize("name", ["play.mp4", "play.avi"])
def test_video_writer_round_trip(tmp_path, name):
    with VideoWriter(tmp_path / name, fps=4, size=(64, 48)) as video:
        for color in COLORS:
            video.append(np.full((48, 64, 3), color, np.uint8))
        assert video.frames_written == len(COLORS)
        assert not (tmp_path / name).exists()  # appears only on close
    assert [path.name for path in tmp_path.iterdir()] == [name]
    frames = read_video(tmp_path / name)
    assert len(frames) == len(COLORS)
    for frame, color in zip(frames, COLORS, strict=True):
        assert frame.shape == (48, 64, 3)
        np.testing.assert_allclose(frame.reshape(-1, 3).mean(axis=0), color, atol=12)


def test_video_writer_rejects_wrong_frames(tmp_path):
    with VideoWriter(tmp_path / "play.mp4") as video:
        with pytest.raises(ValueError, match=r"\(100, 100, 3\)"):
            video.append(np.zeros((100, 100, 3), np.uint8))
        with pytest.raises(TypeError, match="float64"):
            video.append(np.zeros((480, 640, 3)))
        video.append(np.zeros((480, 640, 3), np.uint8))
    assert [path.name for path in tmp_path.iterdir()] == ["play.mp4"]
    with pytest.raises(RuntimeError, match="closed"):
        video.append(np.zeros((480, 640, 3), np.uint8))
    with pytest.raises(ValueError, match="expected one of"):
        VideoWriter(tmp_path / "play.gif")


def test_video_writer_leaves_nothing_after_an_error_or_no_frames(tmp_path):
    with pytest.raises(KeyError), VideoWriter(tmp_path / "a.mp4") as video:
        video.append(np.zeros((480, 640, 3), np.uint8))
        raise KeyError("the play loop failed")
    with VideoWriter(tmp_path / "b.mp4"):
        pass
    assert list(tmp_path.iterdir()) == []
