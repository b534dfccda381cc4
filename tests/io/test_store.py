"""The results store: identity, one directory one run, manifests, and what readers trust."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from jaxcur.core.constants import STREAM
from jaxcur.io import store
from jaxcur.io.files import write_atomic

CONFIG = {"agent": {"alpha": 1.0, "gamma": 0.9}, "seeds": 4, "progress": True}


def ident(**changes) -> dict:
    config = json.loads(json.dumps(CONFIG))
    for key, value in changes.items():
        node, *path = key.split("__")
        if path:
            config[node][path[0]] = value
        else:
            config[node] = value
    return store.identity("fig5", config, presentation=("progress",))


def finished(run_dir: Path, identity: dict | None = None) -> Path:
    writer = store.begin(run_dir, identity or ident())
    writer.write_text("a.txt", "alpha\n")
    writer.write_text("sub/b.txt", "beta\n")
    writer.finish(note="x")
    return run_dir


def test_identity_leaves_out_presentation_keys_and_normalises_tuples() -> None:
    a = store.identity("sweep", {"methods": ("a", "b"), "progress": True}, ("progress",))
    b = store.identity("sweep", {"methods": ["a", "b"], "progress": False}, ("progress",))
    assert a == b == {"kind": "sweep", "stream": STREAM, "config": {"methods": ["a", "b"]}}
    nested = store.identity("play", {"robot": {"kind": "sim", "noise": 1}}, ("robot.noise",))
    assert nested["config"] == {"robot": {"kind": "sim"}}


def test_differing_keys_are_dotted_and_both_ways() -> None:
    a = {"agent": {"alpha": 1, "gamma": 0.9}, "seeds": 4}
    b = {"agent": {"alpha": 2, "gamma": 0.9}, "steps": 9, "seeds": 4}
    assert store.differing_keys(a, b) == ["agent.alpha", "steps"]
    text = store.describe_difference(ident(), ident(agent__alpha=10.0))
    assert text == "agent.alpha: 1.0 there, 10.0 now"


def test_a_finished_run_lists_every_output_with_size_and_checksum(tmp_path: Path) -> None:
    run_dir = finished(tmp_path / "run")
    done = json.loads((run_dir / store.DONE).read_text())
    assert done["kind"] == "fig5" and done["note"] == "x"
    assert set(done["files"]) == {"a.txt", "sub/b.txt"}
    assert done["files"]["a.txt"]["size"] == 6
    assert not (run_dir / store.RUNNING).exists()
    assert store.verify(run_dir) == done


def test_the_same_finished_run_is_skipped_and_another_refused_without_a_write(
    tmp_path: Path,
) -> None:
    run_dir = finished(tmp_path / "run")
    before = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    assert store.begin(run_dir, ident(progress=False)) is None  # presentation only
    with pytest.raises(store.RunRefusedError, match=r"seeds: 4 there, 8 now"):
        store.begin(run_dir, ident(seeds=8))
    with pytest.raises(store.RunRefusedError, match="it holds a fig5 run, this is a sweep run"):
        store.begin(run_dir, store.identity("sweep", CONFIG))
    assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == before


def test_a_run_of_another_random_stream_is_never_taken_for_this_one(tmp_path: Path) -> None:
    """A finished run made under an older stream (its marker says so, or says nothing: stream
    1 had no version) is refused, naming both streams, and left as it is."""
    for old in ({"stream": STREAM - 1}, {}):
        run_dir = finished(tmp_path / f"run{len(old)}", ident() | old)
        if not old:  # written before the stream had a version: no key at all
            marker = json.loads((run_dir / store.DONE).read_text())
            marker.pop("stream")
            (run_dir / store.DONE).write_text(json.dumps(marker))
        before = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
        with pytest.raises(store.RunRefusedError, match=f"random stream {STREAM - 1}, this is "):
            store.begin(run_dir, ident())
        assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == before


def test_a_killed_run_is_cleared_by_its_manifest_and_temporary_names(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    writer = store.begin(run_dir, ident())
    writer.write_text("a.txt", "alpha\n")
    writer.write_text("deep/er/b.txt", "beta\n")
    writer.path("never_written.png")  # killed while writing it
    (run_dir / ".c.csv.x1y2.tmp").write_text("half")  # an atomic write cut short
    (run_dir / "deep" / ".d.mp4.k3.tmp.mp4").write_text("half")  # a video segment's
    assert store.read_marker(run_dir)[0] == "running"
    writer.close()  # the kill: the kernel drops a dead process's lock
    writer = store.begin(run_dir, ident(seeds=8))  # another config: the old run goes
    left = sorted(p.relative_to(run_dir).as_posix() for p in run_dir.rglob("*"))
    assert left == sorted([store.LOCK, store.RUNNING])
    writer.write_text("z.txt", "zeta\n")
    writer.finish()
    assert set(store.verify(run_dir)["files"]) == {"z.txt"}


def test_files_no_run_recorded_are_never_removed(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(store.RunRefusedError, match=r"notes\.txt"):
        store.begin(tmp_path, ident())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    (tmp_path / "notes.txt").unlink()
    (tmp_path / "empty_folder").mkdir()
    assert store.begin(tmp_path, ident()) is not None  # empty folders are nothing


@pytest.mark.parametrize("damage", ["missing", "resized", "changed"])
def test_verify_names_a_damaged_file(tmp_path: Path, damage: str) -> None:
    run_dir = finished(tmp_path / "run")
    target = run_dir / "sub" / "b.txt"
    if damage == "missing":
        target.unlink()
    else:
        target.write_text("beta, longer\n" if damage == "resized" else "BETA\n")
    expected = {"missing": "is missing", "resized": "size", "changed": "checksum"}[damage]
    with pytest.raises(store.CorruptRunError, match=expected) as error:
        store.verify(run_dir)
    assert str(target) in str(error.value)
    with pytest.raises(store.CorruptRunError, match=str(target)):
        store.begin(run_dir, ident())  # the same run is not trusted as done either


def test_verify_refuses_unfinished_and_unreadable_markers(tmp_path: Path) -> None:
    store.begin(tmp_path / "run", ident())
    with pytest.raises(store.CorruptRunError, match="no finished run"):
        store.verify(tmp_path / "run")
    (tmp_path / "run" / store.DONE).write_text("{not json")
    with pytest.raises(store.CorruptRunError, match=str(tmp_path / "run" / store.DONE)):
        store.verify(tmp_path / "run")


def test_finish_refuses_a_manifest_entry_never_written(tmp_path: Path) -> None:
    writer = store.begin(tmp_path, ident())
    writer.path("lost.parquet")
    with pytest.raises(store.CorruptRunError, match=r"lost\.parquet"):
        writer.finish()
    assert not (tmp_path / store.DONE).exists()


def test_outputs_cannot_escape_or_replace_a_marker(tmp_path: Path) -> None:
    writer = store.begin(tmp_path / "run", ident())
    for name in (store.DONE, store.RUNNING, "../outside.txt"):
        with pytest.raises(ValueError, match="cannot be a run's output"):
            writer.path(name)


def test_derived_outputs_enter_the_manifest(tmp_path: Path) -> None:
    run_dir = finished(tmp_path / "run")
    store.add_outputs(run_dir, {"fig.png": lambda tmp: tmp.write_bytes(b"png")}, by="me")
    files = store.verify(run_dir)["files"]
    assert files["fig.png"]["by"] == "me" and files["fig.png"]["size"] == 3
    write_atomic(run_dir / "fig.png", lambda tmp: tmp.write_bytes(b"PNG"))
    with pytest.raises(store.CorruptRunError, match=r"fig\.png"):
        store.verify(run_dir)


def test_reopen_keeps_the_outputs_and_unfinishes(tmp_path: Path) -> None:
    run_dir = finished(tmp_path / "run")
    _, marker = store.read_marker(run_dir)
    writer = store.reopen(run_dir, marker, ident())
    assert store.read_marker(run_dir)[0] == "running"
    assert writer.files == ["a.txt", "sub/b.txt"]
    writer.finish()
    assert set(store.verify(run_dir)["files"]) == {"a.txt", "sub/b.txt"}


def test_finished_runs_are_found_by_marker_in_natural_order(tmp_path: Path) -> None:
    for name in ("10", "2", "a/1"):
        finished(tmp_path / name)
    store.begin(tmp_path / "3", ident())
    finished(tmp_path / ".hidden")
    done, running = store.finished_runs(tmp_path)
    assert done == [tmp_path / "2", tmp_path / "10", tmp_path / "a/1"]
    assert running == [tmp_path / "3"]


def test_the_command_line_check(tmp_path: Path, capsys) -> None:
    run_dir = finished(tmp_path / "run")
    assert store.main([str(run_dir)]) == 0
    assert "a finished fig5 run, 2 files verified" in capsys.readouterr().out
    (run_dir / "a.txt").write_text("ALPHA\n")
    assert store.main([str(run_dir)]) == 2
    assert str(run_dir / "a.txt") in capsys.readouterr().err
    for args, code in (([], 2), (["--help"], 0)):  # --help is not a directory
        with pytest.raises(SystemExit) as exit_:
            store.main(args)
        assert exit_.value.code == code
    assert "usage: python -m jaxcur.io.store" in capsys.readouterr().out


def test_both_markers_record_the_code_that_wrote_them(tmp_path: Path) -> None:
    def git(*args: str) -> subprocess.CompletedProcess:
        package = Path(store.__file__).parent
        return subprocess.run(["git", *args], cwd=package, capture_output=True, text=True)

    head, changes = git("rev-parse", "HEAD"), git("status", "--porcelain", "--untracked-files=no")
    if head.returncode == 0:
        code = {"commit": head.stdout.strip(), "dirty": bool(changes.stdout.strip())}
    else:  # not a git checkout (an installed package, an exported tree)
        code = {"commit": None, "dirty": False}
    code["stream"] = STREAM
    assert store.code_version() == code
    writer = store.begin(tmp_path / "run", ident())
    assert store.code_of(json.loads((tmp_path / "run" / store.RUNNING).read_text())) == code
    writer.finish()
    done = store.verify(tmp_path / "run")
    assert store.code_of(done) == code
    assert store.same_identity(done, ident())  # the code is not part of the identity
    del done["code"]  # a marker from before markers recorded it
    assert store.code_of(done) is None and store.code_label(None) == "unknown"


def test_a_code_version_is_labelled_by_its_short_commit() -> None:
    code = {"commit": "0123456789abcdef", "dirty": False, "stream": STREAM}
    assert store.code_label(code) == "012345678"
    assert store.code_label(code | {"dirty": True}) == "012345678+dirty"
    assert store.code_label(code | {"commit": None}) == "no commit"
    assert store.code_of({"code": {"commit": "0"}}) is None  # not a code version: unknown


def test_another_output_directory_is_advised_as_the_caller_names_it(tmp_path: Path) -> None:
    run_dir = finished(tmp_path / "run")
    with pytest.raises(store.RunRefusedError, match=r"\(hydra\.run\.dir=\.\.\. or hydra\.sweep"):
        store.begin(run_dir, ident(seeds=8))
    with pytest.raises(store.RunRefusedError, match=r"directory \(--out DIR\) to keep both$"):
        store.begin(run_dir, ident(seeds=8), advice="--out DIR")


def test_a_key_added_later_is_left_out_at_the_value_older_runs_had() -> None:
    """`later`: a config key added after runs were recorded (`params.LATER_KEYS`) is in the
    identity only where it differs from the value those runs had, so they stay valid."""
    from jaxcur.apps.fig5 import identity
    from jaxcur.config import ExperimentConfig
    from jaxcur.core.params import WorldConfig

    plain = identity(ExperimentConfig())
    assert "floor_actions" not in plain["config"]["world"]
    robot = identity(ExperimentConfig(world=WorldConfig(n_blocks=4, floor_actions=1)))
    assert robot["config"]["world"]["floor_actions"] == 1
    later = {"a.b": 6}
    assert store.identity("x", {"a": {"b": 6, "c": 1}}, later=later)["config"] == {"a": {"c": 1}}
    assert store.identity("x", {"a": {"b": 2}}, later=later)["config"] == {"a": {"b": 2}}
