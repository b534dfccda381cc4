"""Fig. 6 and Fig. 7: the tables behind them, their matplotlib objects, and the CLI."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
import yaml

from jaxcur.analysis import plots, stats
from jaxcur.io import store
from tests import entry

ROOT = Path(__file__).resolve().parents[2]
N = 4
SEEDS = 4
STEPS = 30
METHODS = ("random", "curiosity")
TRACED_SEED = 1
ACTIONS = 6


def curious_state(seed: int, step: int) -> int:
    """Placement height drifting upward: seeds start 3 steps apart, one height per 10 steps."""
    return min(N - 1, (step - 1 + 3 * seed) // 10)


def synthetic_metrics() -> pd.DataFrame:
    rng = np.random.default_rng(0)
    rows = []
    for method in METHODS:
        for seed in range(SEEDS):
            for step in range(1, STEPS + 1):
                if method == "curiosity":
                    state = curious_state(seed, step)
                else:
                    state = int(rng.integers(0, N))
                rows.append((method, seed, step, state))
    frame = pd.DataFrame(rows, columns=["method", "seed", "step", "state"])
    n = len(frame)
    return pd.DataFrame(
        {
            "method": pd.Categorical(frame["method"], categories=list(METHODS)),
            "seed": frame["seed"].astype(np.int32),
            "step": frame["step"].astype(np.int32),
            "state": frame["state"].astype(np.int32),
            "action": rng.integers(0, ACTIONS, n).astype(np.int32),
            "outcome": rng.choice([-1, 1], n).astype(np.int8),
            "next_state": frame["state"].astype(np.int32),
            "distance": rng.random(n).astype(np.float32),
            "margin_error": rng.random(n).astype(np.float32),
        }
    )


def synthetic_trace() -> pd.DataFrame:
    """One traced seed of curiosity: learning progress decays, P(stable) settles per action."""
    rows = []
    for step in range(STEPS + 1):
        for height in range(N + 1):
            for action in range(ACTIONS):
                if height == N:
                    progress, stable = 0.0, np.nan
                else:
                    progress = (height + 1) * np.exp(-step / (action + 2))
                    target = (action + height) % 3 / 2
                    stable = target + (0.5 - target) * np.exp(-step / 5)
                rows.append(("curiosity", TRACED_SEED, step, height, action, progress, stable))
    frame = pd.DataFrame(
        rows,
        columns=["method", "seed", "step", "height", "action", "learning_progress", "p_stable"],
    )
    # the reward planned on: the observed LP, which only drops when a pair is tried
    frame["reward"] = frame["learning_progress"] ** 0.5
    return frame.astype(
        {
            "seed": np.int32,
            "step": np.int32,
            "height": np.int32,
            "action": np.int32,
            "learning_progress": np.float32,
            "p_stable": np.float32,
        }
    )


@pytest.fixture(scope="module")
def metrics() -> pd.DataFrame:
    return synthetic_metrics()


@pytest.fixture(scope="module")
def trace() -> pd.DataFrame:
    return synthetic_trace()


def write_run(
    out: Path, metrics: pd.DataFrame, trace: pd.DataFrame | None, done: bool = True
) -> Path:
    """A fig5 run directory written through the results store."""
    config = {"world": {"n_blocks": N}, "methods": list(METHODS), "steps": STEPS, "seeds": SEEDS}
    writer = store.begin(out, store.identity("fig5", config))
    writer.write_text("config.yaml", yaml.safe_dump(config, sort_keys=False))
    writer.write("metrics.parquet", metrics.to_parquet)
    if trace is not None:
        writer.write("trace.parquet", trace.to_parquet)
    if done:
        writer.finish()
    return out


@pytest.fixture
def run_dir(tmp_path: Path, metrics: pd.DataFrame, trace: pd.DataFrame) -> Path:
    return write_run(tmp_path / "run", metrics, trace)


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plt.close("all")


def heights() -> list[str]:
    return [f"h{h}" for h in range(N)]


def test_stages_shape_and_sums(metrics: pd.DataFrame) -> None:
    stages = stats.stage_shares(metrics, N)
    assert list(stages.columns) == ["method", "step", *heights()]
    assert len(stages) == len(METHODS) * STEPS
    assert list(pd.unique(stages["method"])) == list(METHODS)
    np.testing.assert_allclose(stages[heights()].sum(axis=1), 1.0)


@pytest.mark.parametrize(
    ("step", "expected"),
    [
        (1, [1.0, 0.0, 0.0, 0.0]),  # every seed still on the floor
        (8, [0.25, 0.75, 0.0, 0.0]),  # seeds 1..3 moved to height one
        (18, [0.0, 0.25, 0.75, 0.0]),  # (17, 20, 23, 26) // 10 = (1, 2, 2, 2)
        (30, [0.0, 0.0, 0.25, 0.75]),
    ],
)
def test_stages_match_hand_counts(metrics: pd.DataFrame, step: int, expected: list[float]) -> None:
    stages = stats.stage_shares(metrics, N)
    row = stages[(stages["method"] == "curiosity") & (stages["step"] == step)]
    np.testing.assert_allclose(row[heights()].to_numpy()[0], expected)


def test_stages_random_matches_counts(metrics: pd.DataFrame) -> None:
    stages = stats.stage_shares(metrics, N)
    rows = metrics[(metrics["method"] == "random") & (metrics["step"] == 5)]
    got = stages[(stages["method"] == "random") & (stages["step"] == 5)][heights()].to_numpy()[0]
    want = [(rows["state"] == h).mean() for h in range(N)]
    np.testing.assert_allclose(got, want)


def test_stages_window_is_a_centered_mean(metrics: pd.DataFrame) -> None:
    raw = stats.stage_shares(metrics, N)
    smooth = stats.stage_shares(metrics, N, window=3)
    np.testing.assert_allclose(smooth[heights()].sum(axis=1), 1.0)
    one = raw[raw["method"] == "curiosity"][heights()].to_numpy()
    got = smooth[smooth["method"] == "curiosity"][heights()].to_numpy()
    np.testing.assert_allclose(got[9], one[8:11].mean(axis=0))  # step 10: steps 9..11
    np.testing.assert_allclose(got[0], one[0:2].mean(axis=0))  # the edge averages what it has
    with pytest.raises(ValueError, match="window"):
        stats.stage_shares(metrics, N, window=0)


def test_stages_reject_out_of_range_states(metrics: pd.DataFrame) -> None:
    with pytest.raises(ValueError, match="outside"):
        stats.stage_shares(metrics, N - 1)


def test_fig6_objects(metrics: pd.DataFrame) -> None:
    fig = plots.fig6(stats.stage_shares(metrics, N), N)
    assert len(fig.axes) == len(METHODS)
    for ax, method in zip(fig.axes, METHODS, strict=True):
        assert ax.get_title() == f"{method}: developmental stages (paper Fig. 6)"
        assert ax.get_xlabel() == "step"
        assert ax.get_ylabel() == "share of placements"
        assert ax.get_ylim() == (0.0, 1.0)
        assert len(ax.collections) == N  # one stacked band per height
    legend = fig.axes[-1].get_legend()
    assert [t.get_text() for t in legend.get_texts()] == [f"height {h}" for h in range(N)]


def test_fig7_objects(trace: pd.DataFrame) -> None:
    fig = plots.fig7(trace, "curiosity", TRACED_SEED)
    axes = np.array(fig.axes).reshape(2, 2)
    labels = [f"action {a}" for a in range(ACTIONS)]
    for row, height in zip(axes, (1, 2), strict=True):
        left, right = row
        assert left.get_title() == f"height {height}: learning progress (Fig. 7 left)"
        assert right.get_title() == f"height {height}: P(stable) (Fig. 7 right)"
        assert left.get_ylabel() == "learning progress"
        assert right.get_ylabel() == "P(stable)"
        assert left.get_xlabel() == right.get_xlabel() == "step"
        for ax in (left, right):
            assert [ln.get_label() for ln in ax.lines if ln.get_label() in labels] == labels
        assert len(left.lines) == ACTIONS
        dashed = [ln for ln in right.lines if ln.get_label() not in labels]
        assert len(dashed) == 1
        assert dashed[0].get_linestyle() == "--"
        np.testing.assert_allclose(dashed[0].get_ydata(), [0.5, 0.5])


def test_fig7_of_a_trace_without_rewards_draws_the_expected_progress(trace: pd.DataFrame) -> None:
    fig = plots.fig7(trace.drop(columns="reward"), "curiosity", TRACED_SEED, heights=(2,))
    left = fig.axes[0]
    assert left.get_title() == "height 2: expected learning progress (Fig. 7 left)"
    want = trace[(trace["height"] == 2) & (trace["action"] == 3)].sort_values("step")
    (line,) = [ln for ln in left.lines if ln.get_label() == "action 3"]
    np.testing.assert_allclose(line.get_ydata(), want["learning_progress"])


def test_fig7_lines_carry_the_trace(trace: pd.DataFrame) -> None:
    fig = plots.fig7(trace, "curiosity", TRACED_SEED, heights=(2,))
    left, right = fig.axes
    want = trace[(trace["height"] == 2) & (trace["action"] == 3)].sort_values("step")
    for ax, column in ((left, "reward"), (right, "p_stable")):
        (line,) = [ln for ln in ax.lines if ln.get_label() == "action 3"]
        np.testing.assert_array_equal(line.get_xdata(), want["step"])
        np.testing.assert_allclose(line.get_ydata(), want[column])
    progress = left.lines[0].get_ydata()
    assert np.all(np.diff(progress) < 0), "the synthetic learning progress decreases"


def test_fig7_unknown_run(trace: pd.DataFrame) -> None:
    with pytest.raises(ValueError, match=r"seed 7.*\[1\]"):
        plots.fig7(trace, "curiosity", 7)
    with pytest.raises(ValueError, match=r"'random'.*\['curiosity'\]"):
        plots.fig7(trace, "random", TRACED_SEED)
    with pytest.raises(ValueError, match="heights"):
        plots.fig7(trace, "curiosity", TRACED_SEED, heights=(N + 1,))


def figures(*args: str | Path) -> entry.Done:
    """jaxcur-figures in this process (`tests.entry`)."""
    return entry.run("figures", *args, cwd=ROOT)


def test_cli_writes_both_figures(run_dir: Path) -> None:
    done = figures(run_dir, "--window", "3")
    assert done.returncode == 0, done.stderr
    fig7 = f"fig7_curiosity_seed{TRACED_SEED}_w3.png"  # named by method, seed and options
    for name in ("fig6_w3.png", fig7):
        path = run_dir / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert str(path) in done.stdout
    assert f"method curiosity, seed {TRACED_SEED}" in done.stdout  # the defaults
    assert not list(run_dir.glob(".*.tmp")), "no temporary files are left behind"
    files = store.verify(run_dir)["files"]  # the figures enter the run's manifest
    assert files["fig6_w3.png"]["by"] == files[fig7]["by"] == "jaxcur-figures"
    assert figures(run_dir).returncode == 0  # drawn again: still a verified run
    assert {"fig6.png", f"fig7_curiosity_seed{TRACED_SEED}.png"} <= set(
        store.verify(run_dir)["files"]
    )


def test_figures_of_other_options_never_overwrite_each_other(run_dir: Path) -> None:
    """Another method, --until or --log-steps writes a file of its own beside the first."""
    assert figures(run_dir).returncode == 0
    first = (run_dir / "fig6.png").read_bytes()
    done = figures(run_dir, "--until", "5", "--log-steps")
    assert done.returncode == 0, done.stderr
    assert (run_dir / "fig6.png").read_bytes() == first
    names = set(store.verify(run_dir)["files"])
    assert {"fig6_until5_log.png", f"fig7_curiosity_seed{TRACED_SEED}_until5_log.png"} <= names


def test_until_and_log_steps_change_what_is_drawn(
    metrics: pd.DataFrame, run_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from jaxcur.apps import figures as app

    drawn = {}
    original = plots.save_png

    def keep(figure, path):  # path: the temporary name the figure is written under
        drawn[Path(path).name] = [(ax.get_xscale(), ax.get_xlim()) for ax in figure.axes]
        original(figure, path)

    monkeypatch.setattr(plots, "save_png", keep)
    assert app.main([str(run_dir), "--until", "5", "--log-steps"]) == 0
    (scales,) = [axes for name, axes in drawn.items() if "fig6_until5_log.png" in name]
    assert [scale for scale, _ in scales if scale != "linear"]  # fig6's panels: log steps
    assert all(scale in ("symlog", "linear") for scale, _ in scales)
    assert max(right for scale, (_, right) in scales if scale == "symlog") <= 5.5  # steps <= 5
    last = int(metrics["step"].max())
    done = figures(run_dir, "--until", str(last + 1))
    assert done.returncode == 2 and f"its last step is {last}" in done.stderr


def test_cli_without_trace(tmp_path: Path, metrics: pd.DataFrame) -> None:
    run_dir = write_run(tmp_path / "run", metrics, None)
    done = figures(run_dir)
    assert done.returncode == 0, done.stderr
    assert (run_dir / "fig6.png").stat().st_size > 0
    assert not list(run_dir.glob("fig7*.png"))
    assert "trace_seeds=[0]" in done.stdout


def test_cli_missing_metrics_exits_2(run_dir: Path) -> None:
    (run_dir / "metrics.parquet").unlink()
    done = figures(run_dir)
    assert done.returncode == 2
    assert str(run_dir / "metrics.parquet") in done.stderr


def test_cli_changed_file_exits_2_naming_it(run_dir: Path) -> None:
    with open(run_dir / "trace.parquet", "r+b") as handle:  # same size, one byte changed
        handle.seek(100)
        byte = handle.read(1)
        handle.seek(100)
        handle.write(bytes([byte[0] ^ 0xFF]))
    done = figures(run_dir)
    assert done.returncode == 2
    assert str(run_dir / "trace.parquet") in done.stderr and "checksum" in done.stderr
    assert not (run_dir / "fig6.png").exists()


def test_cli_refuses_an_unfinished_run(
    tmp_path: Path, metrics: pd.DataFrame, trace: pd.DataFrame
) -> None:
    run_dir = write_run(tmp_path / "run", metrics, trace, done=False)
    done = figures(run_dir)
    assert done.returncode == 2
    assert "no finished run" in done.stderr
    assert not (run_dir / "fig6.png").exists()


@pytest.mark.parametrize("kind", ["sweep", "play"])
def test_cli_skips_other_kinds_with_a_note(tmp_path: Path, kind: str) -> None:
    writer = store.begin(tmp_path / kind, store.identity(kind, {"seeds": 2}))
    writer.write_text("config.yaml", "seeds: 2\n")
    writer.finish()
    done = figures(tmp_path / kind)
    assert done.returncode == 0, done.stderr
    assert f"is a {kind} run" in done.stdout
    assert sorted(p.name for p in (tmp_path / kind).iterdir()) == ["DONE.json", "config.yaml"]


def test_cli_missing_dir_exits_2(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere"
    done = figures(missing)
    assert done.returncode == 2
    assert str(missing) in done.stderr
