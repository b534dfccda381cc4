"""One directory, one process (the lock), and nothing a folder says reaches outside it."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from jaxcur.io import files, store

IDENT = store.identity("fig5", {"seeds": 4})


def snapshot(root: Path) -> dict[str, bytes]:
    """Every file under `root` (links as their target text), by relative path."""
    found = {}
    for path in sorted(root.rglob("*")):
        name = path.relative_to(root).as_posix()
        if path.is_symlink():
            found[name] = os.readlink(path).encode()
        elif path.is_file():
            found[name] = path.read_bytes()
    return found


def finished(run_dir: Path, ident: dict = IDENT, text: str = "alpha\n") -> Path:
    writer = store.begin(run_dir, ident)
    assert writer is not None
    writer.write_text("a.txt", text)
    writer.finish()
    return run_dir


# ----- the lock ------------------------------------------------------------------------------


def test_a_second_writer_is_refused_at_once_naming_the_holder(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    writer = store.begin(run_dir, IDENT)
    writer.write_text("a.txt", "half of a run\n")
    before = snapshot(run_dir)
    for ident in (IDENT, store.identity("fig5", {"seeds": 8})):
        holder = rf"in use by another run \(pid {os.getpid()} on "
        with pytest.raises(store.RunLockedError, match=holder):
            store.begin(run_dir, ident)
    with pytest.raises(store.RunLockedError):
        store.add_outputs(run_dir, {"b.txt": lambda tmp: tmp.write_text("b")}, by="test")
    assert snapshot(run_dir) == before  # the live run's files are untouched
    writer.finish()
    assert not (run_dir / store.LOCK).exists()  # released: nothing left behind
    assert set(store.verify(run_dir)["files"]) == {"a.txt"}
    assert store.begin(run_dir, IDENT) is None  # free again: the finished run is skipped


def test_a_refused_or_skipped_start_releases_the_lock(tmp_path: Path) -> None:
    run_dir = finished(tmp_path / "run")
    with pytest.raises(store.RunRefusedError, match="another config"):
        store.begin(run_dir, store.identity("fig5", {"seeds": 8}))
    assert store.begin(run_dir, IDENT) is None
    assert not (run_dir / store.LOCK).exists()
    with store.lock(run_dir) as held:  # nobody kept it
        assert held.held


def test_a_closed_run_stays_unfinished_and_frees_the_directory(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    with store.begin(run_dir, IDENT) as writer:
        writer.write_text("a.txt", "alpha\n")
    assert store.read_marker(run_dir)[0] == "running"
    with pytest.raises(RuntimeError, match="closed"):
        writer.write_text("b.txt", "too late\n")
    finished(run_dir)  # the next start clears the unfinished run and takes the directory


LOCKER = """
import sys, time
from pathlib import Path
from jaxcur.io import store
held = store.lock(Path(sys.argv[1]))
print("locked", flush=True)
time.sleep(60)
"""


def test_a_lock_left_by_a_killed_process_is_stale_and_taken_over(tmp_path: Path, caplog) -> None:
    run_dir = tmp_path / "run"
    child = subprocess.Popen(
        [sys.executable, "-c", LOCKER, str(run_dir)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "locked"
        with pytest.raises(store.RunLockedError, match=rf"pid {child.pid} on "):
            store.begin(run_dir, IDENT)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    assert json.loads((run_dir / store.LOCK).read_text())["pid"] == child.pid  # left behind
    with caplog.at_level("INFO", logger="jaxcur.store"):
        finished(run_dir)
    assert f"took over the stale lock of pid {child.pid}" in caplog.text
    assert not (run_dir / store.LOCK).exists()


RACER = """
import sys, time
from pathlib import Path
from jaxcur.io import store
run_dir, seeds, go = Path(sys.argv[1]), int(sys.argv[2]), Path(sys.argv[3])
while not go.exists():
    time.sleep(0.001)
try:
    writer = store.begin(run_dir, store.identity("fig5", {"seeds": seeds}))
except store.RunRefusedError as error:
    print("refused", error)
    sys.exit(2)
if writer is None:
    print("skipped")
    sys.exit(0)
for i in range(seeds):
    writer.write_text(f"seed{i}.txt", f"{seeds}:{i}\\n")
    time.sleep(0.05)
writer.finish()
print("finished")
"""


@pytest.mark.parametrize("trial", range(3))
def test_racing_processes_one_finishes_the_others_change_nothing(tmp_path: Path, trial) -> None:
    """K processes, some of one config and some of another, start into one directory at
    once: exactly one writes and finishes, the others are refused (or skip the same finished
    run), and the directory holds the winner's files only, verified."""
    run_dir, go = tmp_path / "run", tmp_path / "go"
    seeds = [3, 3, 4, 5, 4, 3][: 4 + trial]
    racers = [
        subprocess.Popen(
            [sys.executable, "-c", RACER, str(run_dir), str(n), str(go)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for n in seeds
    ]
    time.sleep(1.0)  # every racer imported and waits
    go.touch()
    outcomes = []
    for racer in racers:
        out, err = racer.communicate(timeout=60)
        outcomes.append((racer.returncode, out.split(" ")[0].strip(), out + err))
    winners = [i for i, (code, what, _) in enumerate(outcomes) if what == "finished"]
    assert len(winners) == 1, outcomes
    n = seeds[winners[0]]
    for i, (code, what, text) in enumerate(outcomes):
        if i == winners[0]:
            assert code == 0
        elif what == "skipped":  # arrived after the winner finished, with its config
            assert code == 0 and seeds[i] == n
        else:
            assert code == 2 and what == "refused", text
            assert "in use by another run" in text or "another config" in text, text
    done = store.verify(run_dir)
    assert done["config"] == {"seeds": n}
    assert snapshot(run_dir).keys() == {store.DONE} | {f"seed{i}.txt" for i in range(n)}
    assert all((run_dir / f"seed{i}.txt").read_text() == f"{n}:{i}\n" for i in range(n))


# ----- confinement ---------------------------------------------------------------------------


def victims(tmp_path: Path) -> tuple[Path, Path]:
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "victim").write_text("not yours\n")
    (tmp_path / "victim").write_text("not yours either\n")
    return outside / "victim", tmp_path / "victim"


@pytest.mark.parametrize("entry", ["absolute", "../victim", "sub/../../victim", "link/victim"])
def test_a_manifest_reaching_outside_is_refused_and_nothing_is_touched(
    tmp_path: Path, entry: str
) -> None:
    far, near = victims(tmp_path)
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "link").symlink_to(far.parent)  # a folder link to elsewhere
    name = str(far) if entry == "absolute" else entry
    marker = {"format": store.FORMAT, **IDENT, "started": 0.0, "files": ["a.txt", name]}
    (run_dir / store.RUNNING).write_text(json.dumps(marker))
    (run_dir / "a.txt").write_text("mine\n")
    before = snapshot(tmp_path)
    with pytest.raises(store.CorruptRunError, match=rf"lists '{name}'.*nothing in it or outside"):
        store.begin(run_dir, IDENT)
    assert snapshot(tmp_path) == before
    marker["files"] = {"a.txt": store.file_record(run_dir / "a.txt"), name: store.file_record(far)}
    (run_dir / store.RUNNING).unlink()
    (run_dir / store.DONE).write_text(json.dumps(marker))
    for action in (store.verify, lambda d: store.begin(d, IDENT)):
        with pytest.raises(store.CorruptRunError, match=rf"lists '{name}'"):
            action(run_dir)
    assert far.read_text() == "not yours\n" and near.read_text() == "not yours either\n"


def test_a_marker_that_is_a_link_is_refused(tmp_path: Path) -> None:
    elsewhere = finished(tmp_path / "elsewhere")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / store.DONE).symlink_to(elsewhere / store.DONE)
    with pytest.raises(store.CorruptRunError, match="is a link"):
        store.begin(run_dir, IDENT)
    assert store.verify(elsewhere)


def test_an_output_is_never_written_through_a_link_to_elsewhere(tmp_path: Path) -> None:
    far, _ = victims(tmp_path)
    run_dir = tmp_path / "run"
    writer = store.begin(run_dir, IDENT)
    (run_dir / "figures").symlink_to(far.parent)  # planted while the run writes
    with pytest.raises(store.CorruptRunError, match="resolves to"):
        writer.write_text("figures/victim", "overwritten\n")
    assert far.read_text() == "not yours\n"
    writer.close()


# ----- messages ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("code", "advice"),
    [(errno.ENOSPC, "the disk is full"), (errno.EACCES, "permission denied")],
)
def test_a_full_disk_or_no_permission_names_the_file_and_what_to_do(
    tmp_path: Path, monkeypatch, code: int, advice: str
) -> None:
    def fails(tmp: Path) -> None:
        raise OSError(code, os.strerror(code))

    target = tmp_path / "metrics.parquet"
    with pytest.raises(files.WriteError, match=rf"cannot write {target}: {advice}"):
        files.write_atomic(target, fails)
    assert list(tmp_path.iterdir()) == []  # no temporary file left

    def no_folder(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path / "ro"))

    monkeypatch.setattr(os, "open", no_folder)
    with pytest.raises(store.RunRefusedError, match="permission denied; choose an output"):
        store.begin(tmp_path, IDENT)


def test_a_file_system_without_flock_is_refused_by_name(tmp_path: Path, monkeypatch) -> None:
    def unsupported(fd: int, operation: int) -> None:
        raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))

    monkeypatch.setattr(store.fcntl, "flock", unsupported)
    with pytest.raises(store.RunRefusedError, match=r"does not support flock"):
        store.begin(tmp_path / "run", IDENT)
    assert list((tmp_path / "run").iterdir()) == []


def test_a_kill_while_writing_a_marker_leaves_nothing_in_the_way(tmp_path: Path) -> None:
    """Killed in the run's very first write (RUN.json's temporary name is all there is), or
    between DONE.json and RUN.json's removal (both markers: DONE.json wins)."""
    first = tmp_path / "first"
    first.mkdir()
    (first / ".RUN.json.k3x9_q2a.tmp").write_text('{"form')
    assert store.read_marker(first) == ("empty", None)
    finished(first)
    assert set(snapshot(first)) == {store.DONE, "a.txt"}
    both = finished(tmp_path / "both")
    (both / store.RUNNING).write_text(json.dumps({**IDENT, "files": ["a.txt"]}))
    assert store.begin(both, IDENT) is None
    assert set(snapshot(both)) == {store.DONE, "a.txt"}


def test_a_refused_start_leaves_a_killed_runs_stale_lock_as_it_was(tmp_path: Path) -> None:
    run_dir = finished(tmp_path / "run")
    stale = json.dumps({"pid": 2**22 + 1, "host": "elsewhere", "started": 0.0}) + "\n"
    (run_dir / store.LOCK).write_text(stale)
    before = snapshot(run_dir)
    with pytest.raises(store.RunRefusedError, match="another config"):
        store.begin(run_dir, store.identity("fig5", {"seeds": 8}))
    assert store.begin(run_dir, IDENT) is None  # nothing to do changes nothing either
    assert snapshot(run_dir) == before
    with store.begin(tmp_path / "new", IDENT):
        pass
    assert not (tmp_path / "new" / store.LOCK).exists()  # a lock it made goes with it
