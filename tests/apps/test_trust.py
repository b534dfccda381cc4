"""Results you can trust, end to end: every entry point's run directory is one run,
refusals write nothing, readers trust only verified finished runs, a sweep survives a bad
point, and numbers that cannot be right stop the run."""

from __future__ import annotations

import contextlib
import importlib.util
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from jaxcur.config import ExperimentConfig, from_mapping
from jaxcur.io import store
from tests import entry
from tests.entry import snapshot

ROOT = Path(__file__).resolve().parents[2]
# the environment of the entry points started as processes (`process`)
ENV = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"} | {"MUJOCO_GL": "egl"}
TINY = ("seeds=3", "steps=20", "world.n_blocks=3", "chunk=10", "progress=false")
GRID_A = ("grid.alpha=[0.3,1]", "grid.gamma=[0.9]", "grid.transition_lr=[null]")
GRID_B = ("grid.alpha=[10,100]", "grid.gamma=[0.5]", "grid.transition_lr=[0.1]")
SWEEP = ("seeds=4", "steps=20", "methods=[curiosity]", "progress=false")
# outputs that hold wall times or absolute paths: the same run writes them differently
# (and checkpoint.npz: NumPy's zip entries carry the time they were written)
VOLATILE = {
    "meta.json",
    "DONE.json",
    "RUN.json",
    "summary.json",
    "interactions.parquet",
    "checkpoint.npz",
    "bench.json",
    "scenes.csv",
}


def outputs(run_dir: Path) -> tuple[list[str], dict[str, str]]:
    """(every file name but the markers, the checksums of the deterministic ones)."""
    files = snapshot(run_dir)
    names = sorted(name for name in files if name not in (store.RUNNING, store.DONE))
    return names, {name: digest for name, digest in files.items() if name not in VOLATILE}


def script(name: str, *args: str, timeout: int = 600) -> entry.Done:
    """`jaxcur-<name> args...` in this process (`tests.entry`), from the checkout: its
    exit code, stdout and stderr. Flags (`-m`, `--help`, `--config-name=...`) go first, as
    Hydra reads them. `timeout` is accepted for the callers that pass it; a run in this
    process is not cut short."""
    del timeout
    flags = [a for a in args if a.startswith("-")]
    rest = [a for a in args if not a.startswith("-")]
    return entry.run(name, *flags, *rest, cwd=ROOT)


def process(name: str, *args: str) -> subprocess.Popen:
    """`experiments/<name>.py args...` started as a process of its own, in a process group
    of its own (for the tests of what a process is: killed mid-run), its output discarded."""
    return subprocess.Popen(
        [sys.executable, str(ROOT / "experiments" / f"{name}.py"), *args],
        cwd=ROOT,
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


def alpha_multirun(sweep_dir: Path, *extra: str) -> entry.Done:
    """A tiny fig5 multirun over agent.alpha=0.5,2, random and curiosity, into `sweep_dir`."""
    return script(
        "fig5",
        "-m",
        *TINY,
        "methods=[random,curiosity]",
        "agent.alpha=0.5,2",
        f"hydra.sweep.dir={sweep_dir}",
        *extra,
    )


@pytest.fixture(scope="module")
def sweep_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished vectorized sweep of GRID_A (run once; the tests read copies of it)."""
    out = tmp_path_factory.mktemp("sweep") / "run"
    done = script("sweep", *GRID_A, *SWEEP, f"hydra.run.dir={out}")
    assert done.returncode == 0, done.stderr
    return out


def test_a_sweep_with_another_grid_is_refused_and_keeps_its_table(
    sweep_run: Path, tmp_path: Path
) -> None:
    run_dir = tmp_path / "sweep"
    shutil.copytree(sweep_run, run_dir)
    before = snapshot(run_dir)
    other = script("sweep", *GRID_B, *SWEEP, f"hydra.run.dir={run_dir}")
    assert other.returncode == 2
    assert "grid.alpha: [0.3, 1.0] there, [10.0, 100.0] now" in other.stderr
    assert snapshot(run_dir) == before
    table = pd.read_parquet(run_dir / "sweep.parquet")
    assert sorted(table["alpha"].unique()) == [0.3, 1.0]
    again = script("sweep", *GRID_A, *SWEEP, f"hydra.run.dir={run_dir}")
    assert again.returncode == 0 and "already holds this finished sweep" in again.stdout
    assert snapshot(run_dir) == before


def test_a_refused_fig5_run_changes_no_byte(tmp_path: Path) -> None:
    assert script("fig5", *TINY, "methods=[random]", f"hydra.run.dir={tmp_path}").returncode == 0
    before = snapshot(tmp_path)
    refused = script("fig5", *TINY, "methods=[random]", "seed=3", f"hydra.run.dir={tmp_path}")
    assert refused.returncode == 2 and "seed: 0 there, 3 now" in refused.stderr
    assert snapshot(tmp_path) == before
    assert not (tmp_path / ".hydra").exists()


def test_a_multirun_survives_a_bad_point_and_lists_it(tmp_path: Path) -> None:
    done = script(
        "fig5",
        "-m",
        *TINY,
        "methods=[random]",
        "agent.gamma=1.0,0.5",
        f"hydra.sweep.dir={tmp_path}",
    )
    assert done.returncode == 1
    assert "1 job(s) of this multirun failed" in done.stderr
    assert "job 0 (" in done.stderr and "agent.gamma=1.0 is not allowed" in done.stderr
    assert store.verify(tmp_path / "1")["config"]["agent"]["gamma"] == 0.5  # job 1 ran
    assert not (tmp_path / "0").exists() or not list((tmp_path / "0").iterdir())
    again = script(
        "fig5", "-m", *TINY, "methods=[random]", "agent.gamma=0.5", f"hydra.sweep.dir={tmp_path}"
    )
    assert again.returncode == 0, again.stderr  # the failure record is of the last multirun


@pytest.fixture(scope="module")
def mixed_root(tmp_path_factory: pytest.TempPathFactory, sweep_run: Path) -> Path:
    """A root holding a fig5 multirun, a vectorized sweep and a (finished) play run."""
    root = tmp_path_factory.mktemp("mixed")
    multirun = alpha_multirun(root / "multi")
    assert multirun.returncode == 0, multirun.stderr
    shutil.copytree(sweep_run, root / "vector")
    writer = store.begin(root / "play", store.identity("play", {"interactions": 1}))
    writer.write_text("config.yaml", "interactions: 1\n")
    writer.finish()
    return root


def test_a_multirun_ends_with_the_studys_summary(tmp_path: Path) -> None:
    """The summary aggregate prints and writes, at the end of the multirun itself: the best
    configuration named by its parameters, its interval, the runner-up's difference."""
    done = alpha_multirun(tmp_path)
    assert done.returncode == 0, done.stderr
    assert f"== the study: jaxcur-aggregate {tmp_path}" in done.stdout
    summary = pd.read_csv(tmp_path / "aggregate" / "summary.csv")
    assert sorted(summary["method"]) == ["curiosity", "curiosity", "random", "random"]
    assert sorted(summary["agent.alpha"].unique()) == [0.5, 2.0]
    best = summary[(summary["method"] == "curiosity") & (summary["rank"] == 1)].iloc[0]
    alpha = float(best["agent.alpha"])
    line = f"curiosity: best agent.alpha={alpha!r}: final distance {best['mean']:.4g}"
    assert line in done.stdout
    assert "runner-up agent.alpha=" in done.stdout and "(paired" in done.stdout
    assert (tmp_path / "aggregate" / "heatmap_final_distance.png").exists()


def test_aggregate_reads_vectorized_sweeps_and_skips_play_runs(mixed_root: Path) -> None:
    done = script("aggregate", str(mixed_root))
    assert done.returncode == 0, done.stderr
    assert f"note: skipped {mixed_root / 'play'}: a play run" in done.stdout
    assert "found 3 finished run(s) to aggregate" in done.stdout
    # the multirun (3 blocks, 3 seeds) and the sweep (8 blocks, 4 seeds) are never pooled
    assert "set apart: the runs differ in seeds, world.n_blocks" in done.stdout
    assert not (mixed_root / "aggregate" / "sweep.parquet").exists()
    points = pd.read_parquet(
        mixed_root / "aggregate" / "world.n_blocks=8,seeds=4" / "sweep.parquet"
    )
    assert points["run"].str.startswith("vector/").all()
    assert sorted(points["agent.alpha"].unique()) == [0.3, 1.0]
    assert (points["agent.gamma"] == 0.9).all() and points["agent.transition_lr"].isna().all()
    assert len(points) == 2 * 4  # two grid points x four seeds, one method
    vector = pd.read_parquet(mixed_root / "vector" / "sweep.parquet")
    assert sorted(points["final_distance"]) == sorted(vector["final_distance"])
    runs = pd.read_parquet(mixed_root / "aggregate" / "world.n_blocks=3,seeds=3" / "sweep.parquet")
    assert runs["run"].str.startswith("multi/").all()
    assert sorted(runs["agent.alpha"].unique()) == [0.5, 2.0]
    alone = script("aggregate", str(mixed_root / "vector"))  # a sweep.py directory on its own
    assert alone.returncode == 0, alone.stderr
    assert "no best_worst.png" in alone.stdout
    store.verify(mixed_root / "vector")  # its own sweep.parquet is untouched


def test_aggregate_names_a_changed_file(mixed_root: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(mixed_root / "multi", copy)
    (copy / "1" / "curves.csv").write_text("step\n0\n")
    done = script("aggregate", str(copy))
    assert done.returncode == 2
    assert str(copy / "1" / "curves.csv") in done.stderr


def test_figures_skip_a_vectorized_sweep_with_a_note(mixed_root: Path) -> None:
    done = script("figures", str(mixed_root / "vector"))
    assert done.returncode == 0 and "is a sweep run" in done.stdout


@pytest.mark.parametrize(
    ("alpha", "message"),
    [
        ("1e-46", "agent.alpha=1e-46"),  # below what float32 can hold safely: config
        ("1e39", "agent.alpha=1e+39"),  # above it
    ],
)
def test_alpha_outside_the_dtype_is_refused_before_any_work(
    tmp_path: Path, alpha: str, message: str
) -> None:
    done = script(
        "fig5", *TINY, "methods=[curiosity]", f"agent.alpha={alpha}", f"hydra.run.dir={tmp_path}"
    )
    assert done.returncode == 2
    assert message in done.stderr and "float32" in done.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_signal_that_turns_nan_stops_the_run_naming_it(tmp_path: Path) -> None:
    done = script(
        "fig5",
        "seeds=4",
        "steps=60",
        "chunk=20",
        "methods=[turns_nan]",
        "plugins=[tests.plugins.turns_nan]",
        "trace_seeds=[]",
        "progress=false",
        f"hydra.run.dir={tmp_path}",
    )
    assert done.returncode == 2, done.stderr
    assert "the reward table of signal 'turns_nan' held a non-finite value" in done.stderr
    assert "step 2" in done.stderr  # planned on at step 2, after the first try
    assert store.read_marker(tmp_path)[0] == "running"  # never marked finished
    assert not (tmp_path / "metrics.parquet").exists()


@pytest.mark.parametrize("name", ["fig5", "sweep", "bench", "perception_eval", "play"])
def test_help_lists_only_what_each_entry_point_accepts(name: str) -> None:
    done = script(name, "--help")
    assert done.returncode == 0, done.stderr
    if name == "play":
        assert "robot: katana, sim" in done.stdout
    else:
        assert "robot" not in done.stdout, name
        # the app's own help (configs/hydra/help/engine.yaml), its config shown
        assert f"{name} is powered by Hydra" in done.stdout and "== Config ==" in done.stdout


# ----- "run A, kill it at a random point, run B in the same directory" == B alone -----------


def load_fig5():
    return importlib.import_module("jaxcur.apps.fig5")


class Crash(BaseException):
    """A crash at an output (BaseException: nothing in the run may catch it)."""


# what fig5.run writes before DONE.json (run A traces a seed): metrics.parquet, curves.csv,
# trace.parquet, fig5.png, config.yaml, meta.json
N_OUTPUTS = 6


def crash_at_finish(self, **info):
    raise Crash("finish")


def test_a_crash_at_any_output_then_another_run_gives_that_run_alone(tmp_path, monkeypatch):
    """In process, crashing A at its k-th output for every k (the files A leaves differ)."""
    fig5 = load_fig5()
    a = from_mapping(
        ExperimentConfig,
        {"seeds": 3, "steps": 12, "world": {"n_blocks": 3}, "methods": ["random"], "chunk": 6},
    )
    b = from_mapping(
        ExperimentConfig,
        {
            "seeds": 2,
            "steps": 8,
            "world": {"n_blocks": 3},
            "methods": ["random"],
            "trace_seeds": [],
        },
    )
    fig5.run(b, tmp_path / "fresh", progress=False)
    expected = {k: v for k, v in snapshot(tmp_path / "fresh").items() if k not in VOLATILE}
    real_path = store.Run.path
    # A writes N_OUTPUTS outputs; k < N_OUTPUTS crashes at the k-th, k = N_OUTPUTS at finish
    for k in [*sorted(random.Random(0).sample(range(N_OUTPUTS), 3)), N_OUTPUTS]:
        calls = []

        def crashing(self, name, calls=calls, k=k):
            calls.append(name)
            if len(calls) > k:
                raise Crash(name)
            return real_path(self, name)

        monkeypatch.setattr(store.Run, "path", crashing)
        if k == N_OUTPUTS:
            monkeypatch.setattr(store.Run, "finish", crash_at_finish)
        with pytest.raises(Crash):
            fig5.run(a, tmp_path / str(k), progress=False)
        monkeypatch.undo()
        assert store.read_marker(tmp_path / str(k))[0] == "running"
        fig5.run(b, tmp_path / str(k), progress=False)
        got = {n: v for n, v in snapshot(tmp_path / str(k)).items() if n not in VOLATILE}
        assert got == expected, k
        store.verify(tmp_path / str(k))


def kill_at_random(name: str, args: list[str], run_dir: Path, rng: random.Random) -> None:
    """Starts `experiments/<name>.py args...` as a process, waits until its run has begun
    (RUN.json), then kills it with SIGKILL after a random delay (or lets it finish, if it is
    faster). The kill takes its whole process group, as a killed job's: jaxcur-bench's
    measuring children die with it instead of running on past the test."""
    running = process(name, *args)
    deadline = time.time() + 300
    while not (run_dir / store.RUNNING).exists() and running.poll() is None:
        assert time.time() < deadline
        time.sleep(0.02)
    time.sleep(rng.uniform(0.0, 6.0))
    with contextlib.suppress(ProcessLookupError):  # none left: it finished first
        os.killpg(running.pid, signal.SIGKILL)
    running.wait()


ENTRY_POINTS = {
    "fig5": (
        ("seeds=40", "steps=400", "chunk=50", "methods=[random,curiosity]", "progress=false"),
        (
            "seeds=5",
            "steps=60",
            "agent.alpha=10",
            "methods=[random]",
            "trace_seeds=[]",
            "progress=false",
        ),
    ),
    "sweep": (
        ("grid.alpha=[0.3,1,3]", "grid.gamma=[0.5,0.9]", "seeds=16", "steps=300", "progress=false"),
        (*GRID_B, "seeds=3", "steps=30", "methods=[curiosity]", "progress=false"),
    ),
    "play": (
        ("interactions=6", "frames=[0,1,2,3,4,5]", "progress=false"),
        (
            "interactions=2",
            "seed=5",
            "method=random",
            "frames=[1]",
            "video=false",
            "progress=false",
        ),
    ),
    "bench": (
        (
            "methods=[curiosity,random]",
            "seeds=[64,256]",
            "steps=200",
            "reference_steps=50",
            "job=false",
        ),
        ("quick=true", "job=false"),  # not the job's two fig5 processes: they write nothing here
    ),
    "perception_eval": (("scenes=8",), ("scenes=2", "seed=3")),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(ENTRY_POINTS))
def test_a_killed_run_then_another_config_gives_that_run_alone(name: str, tmp_path: Path) -> None:
    """Run A, kill it at a random point, run B with another config in the same directory:
    exactly the outputs of B in a fresh directory (a play run that logged something is
    refused instead, the directory unchanged: its log is never replaced)."""
    args_a, args_b = ENTRY_POINTS[name]
    fresh = script(name, *args_b, f"hydra.run.dir={tmp_path / 'fresh'}")
    assert fresh.returncode == 0, fresh.stderr
    expected = outputs(tmp_path / "fresh")
    rng = random.Random(name)
    for trial in range(2):
        where = tmp_path / f"trial{trial}"
        kill_at_random(name, [*args_a, f"hydra.run.dir={where}"], where, rng)
        state = store.read_marker(where)[0]
        logged = (where / "interactions.parquet").exists()
        before = snapshot(where)
        done = script(name, *args_b, f"hydra.run.dir={where}")
        if state == "finished":  # A was faster than the kill: B is another config
            assert done.returncode == 2 and snapshot(where) == before
            continue
        if name == "play" and logged:
            assert done.returncode == 2 and "resume=true" in done.stderr
            assert snapshot(where) == before
            continue
        assert done.returncode == 0, done.stderr
        assert outputs(where) == expected
        store.verify(where)
