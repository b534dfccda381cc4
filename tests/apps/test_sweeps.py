"""Hydra multiruns of the Fig. 5 entry point: launchers, per-job core limits, kill and resume.

The entry points run in this process (`tests.entry`), launchers included: the basic
launcher runs the jobs here, joblib and submitit_local start worker processes of their own.
Real processes of our own are kept where a process is what is tested: the thread flags in a
fresh JAX, and the sweep killed mid-run.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from tests import entry

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "experiments" / "fig5.py"
TINY = (
    "seeds=2",
    "steps=10",
    "world.n_blocks=3",
    "methods=[random,curiosity]",
    "trace_seeds=[]",
    "progress=false",
)
# The parent's XLA_FLAGS (a test session's device count) must not decide the jobs' cores:
# the processes below start without it, and the in-process runs (whose launchers' workers
# inherit this environment) with it empty, which `use_host_cores` reads as unset.
ENV = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"} | {"HYDRA_FULL_ERROR": "1"}
RUN_ENV = {"XLA_FLAGS": "", "HYDRA_FULL_ERROR": "1"}
TIMEOUT = 300


def split(*overrides: str) -> list[str]:
    """TINY and `overrides`, Hydra's flags first (they go before the overrides)."""
    flags = [o for o in overrides if o.startswith("-")]
    return [*flags, *TINY, *(o for o in overrides if o not in flags)]


def command(*overrides: str) -> list[str]:
    """experiments/fig5.py with TINY and `overrides`, as a process's argv."""
    return [sys.executable, str(SCRIPT), *split(*overrides)]


def fig5(*overrides: str) -> entry.Done:
    """jaxcur-fig5 with TINY and `overrides`, in this process (`tests.entry`)."""
    return entry.run("fig5", *split(*overrides), env=RUN_ENV, cwd=ROOT)


def run_dirs(sweep_dir: Path) -> list[Path]:
    """The job directories of a sweep (0, 1, ...), in job order."""
    return sorted((p for p in sweep_dir.iterdir() if p.name.isdigit()), key=lambda p: int(p.name))


def assert_finished(sweep_dir: Path, jobs: int) -> None:
    dirs = run_dirs(sweep_dir)
    assert [p.name for p in dirs] == [str(i) for i in range(jobs)]
    for run_dir in dirs:
        assert (run_dir / "DONE.json").exists(), run_dir
        assert (run_dir / "metrics.parquet").stat().st_size > 0, run_dir
    assert not list(sweep_dir.rglob(".*.tmp")), "no temporary files are left behind"


def aggregate(sweep_dir: Path) -> pd.DataFrame:
    done = entry.run("aggregate", sweep_dir, env=RUN_ENV, cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    return pd.read_parquet(sweep_dir / "aggregate" / "sweep.parquet")


def comparable(table: pd.DataFrame, sweep_dir: Path) -> pd.DataFrame:
    """The table without what differs between two identical sweeps: columns that hold the
    sweep's own path (such as `run`) and wall times."""
    dropped = [
        name
        for name in table.columns
        if "wall_time" in str(name)
        or table[name].astype(str).str.contains(str(sweep_dir), regex=False).any()
    ]
    return table.drop(columns=dropped).reset_index(drop=True)


def test_thread_flags_are_accepted_by_this_jaxlib() -> None:
    # XLA aborts the process on an unknown XLA_FLAGS entry, and reads XLA_FLAGS once, when
    # JAX starts its backend: only a fresh process runs them for real.
    code = (
        "from jaxcur.apps import fig5; fig5.use_cores(1); "
        "import os, jax, jax.numpy as jnp; "
        "assert len(jax.devices()) == 1, jax.devices(); "
        "from jaxcur.engine.devices import THREAD_FLAGS; "
        "assert all(f in os.environ['XLA_FLAGS'] for f in THREAD_FLAGS); "
        "x = jnp.ones((64, 64)); print(float(jax.jit(lambda a: (a @ a).sum())(x)))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, env=ENV
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(64.0**3)


@pytest.mark.parametrize(
    ("value", "named", "code"),
    [
        ("0", "cores=0", 2),  # out of range: jaxcur's check, before any work
        ("-2", "cores=-2", 2),
        ("1.5", "full_key: cores", 1),  # wrong type: Hydra's schema, at compose time
        ("true", "full_key: cores", 1),
    ],
)
def test_bad_cores_is_rejected(tmp_path: Path, value: str, named: str, code: int) -> None:
    done = fig5(f"cores={value}", f"hydra.run.dir={tmp_path}")
    assert done.returncode == code
    assert named in done.stdout + done.stderr
    assert list(tmp_path.iterdir()) == []


def test_slurm_launcher_config_composes() -> None:
    done = entry.run(
        "fig5",
        "hydra/launcher=slurm",
        "--cfg",
        "hydra",
        "-p",
        "hydra.launcher",
        env=RUN_ENV,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr
    assert "SlurmLauncher" in done.stdout
    for key in ("partition", "timeout_min", "cpus_per_task", "mem_gb", "gpus_per_node"):
        assert f"\n{key}:" in done.stdout, key
    for key in ("nodes", "tasks_per_node", "array_parallelism", "submitit_folder"):
        assert f"\n{key}:" in done.stdout, key


@pytest.mark.slow  # its two workers are fresh processes: imports and compiles, ~35 s
def test_submitit_local_sweep(tmp_path: Path) -> None:
    done = fig5(
        "-m",
        "hydra/launcher=submitit_local",
        "hydra.launcher.timeout_min=10",
        "cores=1",
        "agent.alpha=0.5,2",
        f"hydra.sweep.dir={tmp_path}",
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert_finished(tmp_path, 2)
    table = aggregate(tmp_path)
    assert sorted(table["agent.alpha"].astype(float).unique()) == [0.5, 2.0]
    assert len(table) == 2 * 2 * 2  # runs x methods x seeds


@pytest.mark.slow  # as submitit_local: two worker processes, ~35 s
def test_joblib_sweep(tmp_path: Path) -> None:
    from joblib.externals.loky import get_reusable_executor

    try:
        done = fig5(
            "-m",
            "hydra/launcher=joblib",
            "hydra.launcher.n_jobs=2",
            "cores=1",
            "agent.alpha=0.1,1",
            f"hydra.sweep.dir={tmp_path}",
        )
    finally:
        # joblib keeps its workers (JAX started with cores=1) for the next Parallel of this
        # process: end them, so no later multirun of the session inherits them
        get_reusable_executor(reuse=True).shutdown(wait=True)
    assert done.returncode == 0, done.stdout + done.stderr
    assert_finished(tmp_path, 2)


def wait_for(path: Path, process: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert process.poll() is None, f"the sweep ended before {path} appeared"
        assert time.monotonic() < deadline, f"{path} did not appear in {timeout} s"
        time.sleep(0.05)


@pytest.mark.slow
def test_killed_sweep_resumes_without_redoing_finished_runs(tmp_path: Path) -> None:
    killed, fresh = tmp_path / "killed", tmp_path / "fresh"
    sweep = ("-m", "cores=1", "agent.alpha=0.5,1,2")
    # a real process, killed by SIGKILL inside its second job; the resume runs in-process
    process = subprocess.Popen(
        command(*sweep, f"hydra.sweep.dir={killed}"),
        cwd=ROOT,
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        wait_for(killed / "0" / "DONE.json", process, TIMEOUT)
        wait_for(killed / "1" / "RUN.json", process, 30)  # kill it inside the second job
    finally:
        with contextlib.suppress(ProcessLookupError):  # the whole group, as a crash would
            os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=30)
    first = killed / "0" / "DONE.json"
    before = (first.stat().st_mtime_ns, first.read_bytes())
    assert not (killed / "1" / "DONE.json").exists()

    done = fig5(*sweep, f"hydra.sweep.dir={killed}")
    assert done.returncode == 0, done.stdout + done.stderr
    assert_finished(killed, 3)
    assert (first.stat().st_mtime_ns, first.read_bytes()) == before, "job 0 was not redone"
    assert "already holds this finished run" in done.stdout

    done = fig5(*sweep, f"hydra.sweep.dir={fresh}")
    assert done.returncode == 0, done.stdout + done.stderr
    assert_finished(fresh, 3)
    for resumed, uninterrupted in zip(run_dirs(killed), run_dirs(fresh), strict=True):
        pd.testing.assert_frame_equal(
            pd.read_parquet(resumed / "metrics.parquet"),
            pd.read_parquet(uninterrupted / "metrics.parquet"),
        )
    pd.testing.assert_frame_equal(
        comparable(aggregate(killed), killed), comparable(aggregate(fresh), fresh)
    )
