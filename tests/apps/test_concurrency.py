"""Runs that share a directory, sweeps that are refused or cut by Ctrl-C, disks that fill.

Real processes where a process is what is tested: several started into one run directory,
and a Ctrl-C (SIGINT to the process group, as a terminal sends it); the rest in-process.
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml

from jaxcur.apps import launch
from jaxcur.io import store
from tests import entry
from tests.apps.test_sweeps import ENV, RUN_ENV, command, fig5, split

ROOT = Path(__file__).resolve().parents[2]


def snapshot(root: Path) -> dict[str, tuple[int, bytes]]:
    """Every file under `root`: (mtime in ns, bytes), by relative path."""
    return {
        path.relative_to(root).as_posix(): (path.stat().st_mtime_ns, path.read_bytes())
        for path in sorted(root.rglob("*"))
        if path.is_file()
    }


@pytest.mark.slow  # three JAX processes, ~18 s; tests/io/test_lock.py races the store's in 2 s
def test_processes_started_into_one_directory_one_finishes_the_others_change_nothing(
    tmp_path: Path,
) -> None:
    """Three jaxcur-fig5 processes (two of one config, one of another) into one run
    directory: one runs; each other is refused at once naming the holder, or finds the
    finished run (its own config: skipped; another: refused); the directory is the run's."""
    run_dir = tmp_path / "run"
    seeds = [2, 3, 2]
    processes = [
        subprocess.Popen(
            command(f"seeds={n}", f"hydra.run.dir={run_dir}"),
            cwd=ROOT,
            env=ENV,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for n in seeds
    ]
    outcomes = [(p.wait(timeout=300), p.stdout.read()) for p in processes]  # type: ignore[union-attr]
    wrote = [i for i, (code, out) in enumerate(outcomes) if code == 0 and "wrote" in out]
    assert len(wrote) == 1, outcomes
    winner = seeds[wrote[0]]
    for i, (code, out) in enumerate(outcomes):
        if i == wrote[0]:
            continue
        if code == 0:  # came after the finished run of its own config
            assert "already holds this finished run" in out and seeds[i] == winner, out
        else:
            assert code == 2, out
            assert "is in use by another run (pid" in out or "another config" in out, out
            assert "Traceback" not in out, out
    done = store.verify(run_dir)
    assert set(snapshot(run_dir)) == {store.DONE, *done["files"]}  # no lock, no stray
    assert yaml.safe_load((run_dir / "config.yaml").read_text())["seeds"] == winner
    metrics = pd.read_parquet(run_dir / "metrics.parquet")
    assert sorted(metrics["seed"].unique()) == list(range(winner))


def test_a_sweep_refused_in_every_job_changes_no_file(tmp_path: Path) -> None:
    sweep = ("-m", "agent.alpha=0.5,1", f"hydra.sweep.dir={tmp_path}")
    done = fig5(*sweep)
    assert done.returncode == 0, done.stdout + done.stderr
    before = snapshot(tmp_path)
    assert "multirun.yaml" in before
    time.sleep(0.01)  # a rewrite would show in the mtimes
    refused = fig5(*sweep, "seeds=3")  # another config in each job's directory
    assert refused.returncode == 1, refused.stdout + refused.stderr
    assert "2 job(s) of this multirun failed" in refused.stderr
    assert "holds a finished run of another config" in refused.stderr
    assert "no study summary: no job of this multirun ran" in refused.stdout
    assert snapshot(tmp_path) == before
    fresh = tmp_path / "never"
    refused = fig5("-m", "agent.alpha=-1,-2", f"hydra.sweep.dir={fresh}")
    assert refused.returncode == 1 and not fresh.exists(), refused.stderr  # bad config


def test_a_full_disk_names_the_file_and_leaves_the_run_to_resume(tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pq.ParquetWriter, "write_table", full)
    done = fig5(f"hydra.run.dir={tmp_path}")
    assert done.returncode == 2, done.stdout + done.stderr
    assert f"error: cannot write {tmp_path / 'metrics.parquet'}: the disk is full" in done.stderr
    assert "run the same command again" in done.stderr and "Traceback" not in done.stderr
    assert store.read_marker(tmp_path)[0] == "running"
    assert not list(tmp_path.glob(".*.tmp")) and not (tmp_path / store.LOCK).exists()
    monkeypatch.undo()
    done = fig5(f"hydra.run.dir={tmp_path}")
    assert done.returncode == 0, done.stdout + done.stderr
    store.verify(tmp_path)


def test_a_swallowed_ctrl_c_still_ends_the_job(monkeypatch) -> None:
    """A library that catches the KeyboardInterrupt does not make the job go on."""
    ended = []
    monkeypatch.setattr(launch, "_interrupts", [])
    monkeypatch.setattr(launch, "in_multirun", lambda: False)
    monkeypatch.setattr(launch, "interrupted", lambda: ended.append("exit 130"))
    with launch.job():
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5)
        except KeyboardInterrupt:
            pass  # swallowed
    assert ended == ["exit 130"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # put back


@pytest.mark.slow  # a JAX process, ~12 s
def test_ctrl_c_ends_a_sweep_with_130_and_nothing_half_written(tmp_path: Path) -> None:
    sweep = ("-m", "steps=4000", "agent.alpha=0.5,1", f"hydra.sweep.dir={tmp_path}")
    process = subprocess.Popen(
        command(*sweep),
        cwd=ROOT,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    lines = []
    assert process.stdout is not None
    for line in process.stdout:  # Ctrl-C as the first job starts compiling
        lines.append(line)
        if ": compiling " in line or "loaded" in line:
            break
    os.killpg(process.pid, signal.SIGINT)
    out = "".join(lines) + process.stdout.read()
    assert process.wait(timeout=60) == launch.INTERRUPTED, out
    assert "interrupted (Ctrl-C)" in out and "Traceback" not in out, out
    assert store.read_marker(tmp_path / "0")[0] == "running"
    assert not (tmp_path / "1").exists()  # the sweep ended, it did not go on to job 1
    assert not list(tmp_path.rglob(".*.tmp"))
    done = entry.run("fig5", *split(*sweep), env=RUN_ENV, cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    assert all(store.verify(tmp_path / job) for job in ("0", "1"))
    assert not list(tmp_path.rglob(f"**/{store.LOCK}"))


@pytest.mark.parametrize("held", [True, False])
def test_readers_that_write_take_the_lock(tmp_path: Path, held: bool) -> None:
    done = fig5(f"hydra.run.dir={tmp_path / 'run'}")
    assert done.returncode == 0, done.stdout + done.stderr
    lock = store.lock(tmp_path / "run") if held else None
    drawn = entry.run("figures", tmp_path / "run", env=RUN_ENV, cwd=ROOT)
    if lock is not None:
        lock.release()
        assert drawn.returncode == 2 and "is in use by another run" in drawn.stderr
        assert not any(name.startswith("fig6") for name in snapshot(tmp_path / "run"))
    else:
        assert drawn.returncode == 0, drawn.stdout + drawn.stderr
        store.verify(tmp_path / "run")


@pytest.mark.parametrize("multirun", [False, True])
def test_a_directory_that_cannot_be_written_is_named_with_what_to_do(
    tmp_path: Path, monkeypatch, multirun: bool
) -> None:
    """As a read-only directory does to a user (this test runs as root, whom a mode bit would
    not stop, so the refusal is the file system's own error, injected)."""
    read_only = tmp_path / "ro"
    real_mkdir = Path.mkdir

    def mkdir(self: Path, *args, **kwargs) -> None:
        if self == read_only or read_only in self.parents:
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(self))
        real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", mkdir)
    where = "hydra.sweep.dir" if multirun else "hydra.run.dir"
    done = fig5(*(["-m"] if multirun else []), f"{where}={read_only / 'out'}")
    assert done.returncode == 2, done.stdout + done.stderr
    message = f"error: cannot write {read_only / 'out'}: permission denied; choose an output"
    assert message in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert not read_only.exists()
