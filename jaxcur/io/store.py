"""The results store: one directory, one run, identified by everything that shapes it.

A run directory moves through three states, each told by a marker file:

- *empty*: nothing there (or nothing but empty folders).
- *running*: `RUN.json` holds the run's kind, its identity and the manifest of every file
  the run has started to write (a name enters the manifest before its file is renamed into
  place). A killed run stays in this state.
- *finished*: `DONE.json`, written last, holds the kind, the identity and the manifest with
  each file's size and SHA-256. Readers trust a directory only in this state, and only after
  `verify` agrees with its manifest.

A run's *identity* is its whole resolved config minus the keys that only change how it is
shown (progress bars, video on/off): `identity`. Starting a run (`begin`) where

- a finished run of the same identity lies: nothing to do (the caller skips it);
- a finished run of another identity lies: `RunRefusedError`, naming the differing keys;
- an unfinished run lies: that run's files are removed first, by its manifest and by the
  temporary-name pattern of `jaxcur.io.files.atomic_path`, never by guessing;
- files lie that no run recorded: `RunRefusedError`, naming them.

A refused run writes nothing. Every file is written atomically (temporary name, rename).

*One directory, one process*: `begin` first takes the directory's lock (`lock`: an `flock` on
`.jaxcur.lock`, with the holder's pid, host, start and command in it) and the Run holds it
until `finish` or `close`; a second process is refused at once, naming the holder. The kernel
drops the lock of a process that dies, so a lock left by a killed run is stale and taken over.

*Nothing a folder says reaches outside it*: a marker whose manifest lists an absolute path, a
`..`, or a name that resolves (through links too) outside the directory is refused, naming
the entry, before any file is touched (`read_marker`); so is a marker that is itself a link.

Both markers also record the code that wrote them (`code_version`: commit, dirty flag, random
stream), which is not part of the identity: readers warn where they set versions side by side.
"""

from __future__ import annotations

import contextlib
import datetime
import fcntl
import functools
import hashlib
import json
import logging
import os
import re
import socket
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path, PurePosixPath
from typing import Any

from jaxcur.core.constants import STREAM
from jaxcur.io.files import atomic_path, cannot_write, natural_key, write_atomic, write_json
from jaxcur.io.provenance import git_commit

RUNNING = "RUN.json"  # marker of a run in progress, with its manifest so far
DONE = "DONE.json"  # marker of a finished run, with its verified manifest; written last
MARKERS = (RUNNING, DONE)
LOCK = ".jaxcur.lock"  # the directory's lock (`lock`), held by the one process writing there
OPEN_FLAGS = os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW  # the lock file's (no link)
TEMPORARY = re.compile(r"^\..+\.tmp(\.\w+)?$")  # `atomic_path` and VideoWriter names
# a marker's own atomic write cut short (by a kill in the run's very first write): no file of
# anyone else's, so no reason to call the directory foreign; the next start removes it
MARKER_TEMPORARY = re.compile(r"^\.(RUN|DONE)\.json\.\w+\.tmp$")
FORMAT = 1  # version of the marker files' layout


class RunRefusedError(Exception):
    """A run cannot start (or resume) in this directory; nothing was written."""


class CorruptRunError(Exception):
    """A finished run's files do not match its manifest (missing, resized or changed)."""


class RunLockedError(RunRefusedError):
    """Another live process holds the run directory's lock."""


log = logging.getLogger("jaxcur.store")


# ----- identity ------------------------------------------------------------------------------


def identity(
    kind: str,
    config: Mapping[str, Any],
    presentation: Iterable[str] = (),
    later: Mapping[str, Any] | None = None,
) -> dict:
    """The identity of a run: its kind and resolved config without the presentation keys.

    Args:
      kind: what wrote the run ("fig5", "sweep", "play", "bench", "perception_eval").
      config: the resolved config as plain nested mappings.
      presentation: dotted keys that change only how the run is shown, e.g. "progress".
      later: dotted keys added to the config after runs were recorded, each with the value
        that reproduces those runs: left out at that value, so the older runs stay valid.

    Returns:
      {"kind": kind, "stream": the random stream's version (`constants.STREAM`, SPEC §1),
      "config": the config as JSON-normal data (tuples as lists)}.
    """
    plain = json.loads(json.dumps(config, default=_jsonable))
    # (key, always, value): a presentation key always goes, a later key only at its value
    dropped = [(key, True, None) for key in presentation]
    dropped += [(key, False, value) for key, value in (later or {}).items()]
    for key, always, value in dropped:
        *parents, last = key.split(".")
        node = plain
        for part in parents:
            node = node.get(part, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict) and (always or node.get(last) == value):
            node.pop(last, None)
    return {"kind": kind, "stream": STREAM, "config": plain}


def _jsonable(value: Any) -> Any:
    if isinstance(value, (tuple, set, frozenset)):
        return list(value)
    if hasattr(value, "item"):  # NumPy scalars
        return value.item()
    raise TypeError(f"{value!r} ({type(value).__name__}) cannot be part of a run's identity")


def differing_keys(a: Any, b: Any, prefix: str = "") -> list[str]:
    """The dotted keys whose values differ between two nested mappings (both ways)."""
    if not isinstance(a, dict) or not isinstance(b, dict):
        return [] if a == b else [prefix or "(whole config)"]
    keys: list[str] = []
    for key in sorted(set(a) | set(b), key=str):
        where = f"{prefix}.{key}" if prefix else str(key)
        if key not in a or key not in b:
            keys.append(where)
        else:
            keys += differing_keys(a[key], b[key], where)
    return keys


def describe_difference(saved: Mapping[str, Any], wanted: Mapping[str, Any]) -> str:
    """'kind fig5 vs sweep' or 'agent.alpha: 1.0 here, 10.0 asked; seeds: ...' (at most 8)."""
    if saved.get("kind") != wanted.get("kind"):
        return f"it holds a {saved.get('kind')} run, this is a {wanted.get('kind')} run"
    if saved.get("stream") != wanted.get("stream"):
        return (
            f"it holds a run of random stream {saved.get('stream', 1)}, this is stream "
            f"{wanted.get('stream')} (SPEC §1): its draws, and so its results, differ"
        )
    keys = differing_keys(saved.get("config"), wanted.get("config"))
    parts = [
        f"{key}: {_lookup(saved['config'], key)!r} there, {_lookup(wanted['config'], key)!r} now"
        for key in keys[:8]
    ]
    more = f" (and {len(keys) - 8} more)" if len(keys) > 8 else ""
    return "; ".join(parts) + more


def _lookup(config: Any, dotted: str) -> Any:
    node = config
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return "<absent>"
        node = node[part]
    return node


# ----- the lock: one directory, one process --------------------------------------------------


class DirectoryLock:
    """An exclusive advisory lock (`flock`) on a run directory, held until `release`.

    The lock file holds who took it (pid, host, start, command), so a refused process can
    name the holder. `flock` belongs to the open file: the kernel releases it when the holder
    dies, and the next process takes it over (the file's old content names a stale holder).
    The file is removed on release; a process that opened it just before is told by its inode
    and tries again, so two holders never coexist.
    """

    def __init__(self, run_dir: Path) -> None:
        self.dir = Path(run_dir)
        self.path = self.dir / LOCK
        self._fd: int | None = None
        self._found = b""  # the lock file's content when taken (a stale holder's, or none)
        self.stale: dict | None = None  # the holder a dead process left in the file, if any

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> DirectoryLock:
        """Takes the lock at once or raises.

        Raises:
          RunLockedError: a live process holds it (the message names it).
          RunRefusedError: the directory cannot be created or written (permission, full disk).
        """
        if self._fd is not None:
            return self
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise RunRefusedError(cannot_write(self.dir, error)) from error
        while True:
            try:
                fd = os.open(self.path, OPEN_FLAGS, 0o644)
            except OSError as error:
                raise RunRefusedError(cannot_write(self.path, error)) from error
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _holder_in(os.pread(fd, 1 << 16, 0))
                os.close(fd)
                raise RunLockedError(
                    f"{self.dir} is in use by another run ({describe_holder(holder)}); "
                    "wait for it to end, or choose another output directory"
                ) from None
            except OSError as error:  # a file system without flock (an old NFS mount)
                if os.fstat(fd).st_size == 0:  # made just now: nobody can hold it here
                    os.unlink(self.path)
                os.close(fd)
                raise RunRefusedError(
                    f"cannot lock {self.path}: {error.strerror}; this file system does not "
                    "support flock, so two runs could mix this directory: choose an output "
                    "directory on a local disk (or a mount with flock support)"
                ) from error
            try:
                same = os.stat(self.path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # its holder released and removed the file meanwhile: try again
        self._found = os.pread(fd, 1 << 16, 0)  # what `abandon` puts back
        self.stale = _holder_in(self._found) or None
        if self.stale:
            log.info("%s: took over the stale lock of %s", self.dir, describe_holder(self.stale))
        holder = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": time.time(),
            "command": sys.argv,
        }
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(holder) + "\n").encode(), 0)
        except OSError as error:
            os.close(fd)
            raise RunRefusedError(cannot_write(self.path, error)) from error
        self._fd = fd
        return self

    def release(self) -> None:
        """Removes the lock file and drops the lock (nothing if not held)."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        os.close(self._fd)
        self._fd = None

    def abandon(self) -> None:
        """Drops the lock leaving the directory as it was found: a stale lock file (a killed
        run's) gets its old content back, a new one is removed. For a start that is refused
        or finds nothing to do, which must change no byte."""
        if self._fd is None or not self._found:
            self.release()
            return
        with contextlib.suppress(OSError):
            os.ftruncate(self._fd, 0)
            os.pwrite(self._fd, self._found, 0)
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> DirectoryLock:
        return self.acquire()

    def __exit__(self, kind: type[BaseException] | None, *exc: object) -> None:
        self.abandon() if kind is not None else self.release()

    def __del__(self) -> None:  # an abandoned lock is released as its process's death would
        self.release()


def lock(run_dir: Path) -> DirectoryLock:
    """The run directory's lock, taken (see `DirectoryLock`); creates the directory."""
    return DirectoryLock(run_dir).acquire()


def holder(run_dir: Path) -> dict | None:
    """The live process on this host that holds `run_dir`'s lock (pid, host, started,
    command), or None: no lock, or a stale one, or one taken on another host (whose process
    cannot be checked from here). Reads only: a reader never takes the lock, so it can never
    refuse a run that is starting."""
    try:
        fd = os.open(Path(run_dir) / LOCK, os.O_RDONLY | os.O_CLOEXEC | os.O_NOFOLLOW)
    except OSError:
        return None
    try:
        found = _holder_in(os.pread(fd, 1 << 16, 0))
    except OSError:
        return None
    finally:
        os.close(fd)
    pid = found.get("pid")
    if not isinstance(pid, int) or found.get("host") != socket.gethostname():
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:  # alive, another user's
        pass
    return found


def _holder_in(data: bytes) -> dict:
    """The holder a lock file's bytes name ({} where they name none)."""
    try:
        holder = json.loads(data or b"{}")
    except ValueError:
        return {}
    return holder if isinstance(holder, dict) else {}


def describe_holder(holder: Mapping[str, Any]) -> str:
    """'pid 123 on host, started 2026-12-23 19:40:01: jaxcur-fig5 seeds=3'."""
    if not holder.get("pid"):
        return "a process that is just starting"
    started = holder.get("started")
    when = (
        datetime.datetime.fromtimestamp(started).strftime("%Y-%m-%d %H:%M:%S")
        if isinstance(started, (int, float))
        else "at an unknown time"
    )
    command = holder.get("command")
    shown = " ".join(Path(command[0]).name.split() + list(command[1:])) if command else "?"
    return f"pid {holder['pid']} on {holder.get('host', '?')}, started {when}: {shown}"


# ----- the code a run ran -------------------------------------------------------------------


@functools.cache
def _checkout() -> tuple[str | None, bool]:
    commit, _, flag = (git_commit() or "").partition("+")
    return commit or None, flag == "dirty"


def code_version() -> dict:
    """The code this process runs, as every marker records it (git asked once a process):
    {"commit": the checkout's commit, None outside a git checkout; "dirty": whether tracked
    files differ from it; "stream": the random stream's version (`constants.STREAM`)}."""
    commit, dirty = _checkout()
    return {"commit": commit, "dirty": dirty, "stream": STREAM}


def code_of(marker: Mapping[str, Any]) -> dict | None:
    """The code version a marker (RUN.json or DONE.json) records; None where it records none
    (a run written before markers held it): unknown."""
    code = marker.get("code")
    if not isinstance(code, dict) or set(code) != {"commit", "dirty", "stream"}:
        return None
    return code


def code_label(code: Mapping[str, Any] | None) -> str:
    """A code version's commit, short: '1a2b3c4d5' (9 digits), '1a2b3c4d5+dirty', 'no commit'
    (not run from a git checkout) or 'unknown' (None: not recorded)."""
    if code is None:
        return "unknown"
    if not isinstance(code["commit"], str):
        return "no commit"
    return code["commit"][:9] + ("+dirty" if code["dirty"] else "")


# ----- the state of a directory --------------------------------------------------------------


def read_marker(run_dir: Path) -> tuple[str, dict | None]:
    """("finished" | "running" | "empty" | "foreign", the marker's content or None).

    "foreign": the directory holds files but no marker (not written by a jaxcur run).

    Raises:
      CorruptRunError: a marker is not readable JSON of this format.
    """
    run_dir = Path(run_dir)
    for name, state in ((DONE, "finished"), (RUNNING, "running")):
        path = run_dir / name
        if path.is_symlink():
            raise CorruptRunError(
                f"{path} is a link (to {os.readlink(path)}); a run's marker is a file of its "
                "own: the directory is refused and nothing was touched"
            )
        if path.exists():
            try:
                marker = json.loads(path.read_text())
            except (OSError, ValueError) as error:
                raise CorruptRunError(f"{path} is not readable: {error}") from error
            if not isinstance(marker, dict) or not isinstance(marker.get("files"), (dict, list)):
                raise CorruptRunError(f"{path} is not a run marker (no 'files' manifest)")
            for entry in marker["files"]:
                confined(run_dir, entry, path)
            return state, marker
    return ("foreign" if _entries(run_dir) else "empty"), None


def confined(run_dir: Path, entry: Any, listed_in: Path | None = None) -> Path:
    """The path of manifest entry `entry` in `run_dir`, if it stays there.

    Raises:
      CorruptRunError: `entry` is not a relative POSIX path, is a marker, has a `..`, or
        resolves (through links too) outside `run_dir`, naming it; nothing is touched.
    """
    where = f"{listed_in} lists" if listed_in is not None else f"{run_dir}: output"
    refused = "the directory is refused, and nothing in it or outside it was touched"
    parts = PurePosixPath(entry).parts if isinstance(entry, str) else ()
    if not parts or entry.startswith("/") or ".." in parts or entry in MARKERS:
        raise CorruptRunError(
            f"{where} {entry!r}, which is not a file inside the run directory; {refused}"
        )
    path = Path(run_dir) / entry
    resolved = path.resolve()
    if not resolved.is_relative_to(Path(run_dir).resolve()):
        raise CorruptRunError(
            f"{where} {entry!r}, which resolves to {resolved}, outside {run_dir}; {refused}"
        )
    return path


def _entries(run_dir: Path) -> list[str]:
    """Every file under `run_dir`, relative, as POSIX paths (empty folders do not count)."""
    if not run_dir.is_dir():
        return []
    found = []
    for here, _, files in os.walk(run_dir):
        for name in files:
            found.append((Path(here) / name).relative_to(run_dir).as_posix())
    return sorted(name for name in found if name != LOCK and not MARKER_TEMPORARY.match(name))


def _manifest_names(marker: Mapping[str, Any]) -> list[str]:
    return list(marker["files"])  # a list while running, a mapping to records when finished


# ----- a run being written -------------------------------------------------------------------


class Run:
    """A run in progress in its directory: every output goes through `path` or `write`.

    It holds the directory's lock (`lock`) until `finish` or `close`; as a context manager
    it closes on leaving (an unfinished run stays unfinished, for the next start to clear).
    """

    opened = 0  # the runs this process has begun or reopened (for the multirun's records)

    def __init__(
        self,
        run_dir: Path,
        ident: dict,
        files: Iterable[str] = (),
        held: DirectoryLock | None = None,
    ) -> None:
        self.dir = Path(run_dir)
        self._lock = held if held is not None else lock(self.dir)
        self.identity = ident
        self.files: list[str] = list(dict.fromkeys(files))
        self.started = time.time()
        self._save()
        Run.opened += 1

    def close(self) -> None:
        """Releases the directory without finishing the run (it stays unfinished)."""
        self._lock.release()

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _save(self) -> None:
        write_json(
            self.dir / RUNNING,
            {
                "format": FORMAT,
                **self.identity,
                "code": code_version(),
                "started": self.started,
                "files": self.files,
            },
        )

    def path(self, name: str) -> Path:
        """The final path of output `name` (relative to the run directory), entered in the
        manifest first, so a crash while writing it still leaves it findable."""
        name = output_name(name)
        if not self._lock.held:
            raise RuntimeError(f"{self.dir}: the run was closed; {name} cannot be written")
        target = confined(self.dir, name)
        if name not in self.files:
            self.files.append(name)
            self._save()
        target.parent.mkdir(parents=True, exist_ok=True)
        return target

    def write(self, name: str, write: Callable[[Path], Any]) -> Path:
        """Writes output `name` atomically through `write(tmp_path)`."""
        target = self.path(name)
        write_atomic(target, write)
        return target

    def write_text(self, name: str, text: str) -> Path:
        return self.write(name, lambda tmp: tmp.write_text(text))

    def write_json(self, name: str, data: Any) -> Path:
        target = self.path(name)
        write_json(target, data)
        return target

    @contextlib.contextmanager
    def atomic(self, name: str) -> Iterator[Path]:
        """A temporary path for output `name`, renamed onto it when the block succeeds."""
        with atomic_path(self.path(name)) as tmp:
            yield tmp

    def finish(self, **info: Any) -> dict:
        """Checks every output of the manifest is in place, then writes DONE.json with each
        file's size and SHA-256, and removes RUN.json. Call it after every other output.

        Raises:
          CorruptRunError: an output in the manifest is missing (its write failed unnoticed).
        """
        missing = [name for name in self.files if not (self.dir / name).is_file()]
        if missing:
            raise CorruptRunError(f"{self.dir}: outputs never written: {', '.join(missing)}")
        files = {name: file_record(self.dir / name) for name in self.files}
        done = {
            "format": FORMAT,
            **self.identity,
            "code": code_version(),
            "started": self.started,
            "finished": time.time(),
            **info,
            "files": files,
        }
        write_json(self.dir / DONE, done)
        (self.dir / RUNNING).unlink(missing_ok=True)
        self.close()
        return done


def output_name(name: str) -> str:
    """`name` as a manifest entry (POSIX, relative); raises ValueError for a marker's name or
    a path outside the run directory."""
    name = Path(name).as_posix()
    if name in MARKERS or name.startswith("../") or Path(name).is_absolute():
        raise ValueError(f"{name!r} cannot be a run's output")
    return name


def file_record(path: Path) -> dict:
    """{'size': bytes, 'sha256': hex digest} of a file."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return {"size": path.stat().st_size, "sha256": digest.hexdigest()}


HYDRA_ADVICE = "hydra.run.dir=... or hydra.sweep.dir=..."  # how a Hydra app names its directory


def begin(
    run_dir: Path, ident: dict, held: DirectoryLock | None = None, advice: str = HYDRA_ADVICE
) -> Run | None:
    """Starts a run of `ident` in `run_dir` (see the module docstring for each state), after
    taking the directory's lock (or with `held`, the lock the caller took to read first);
    `advice` says how the caller's user names another directory (an argparse app: its option).

    Returns:
      The Run to write through, holding the lock, or None if `run_dir` already holds this
      finished run (and its files match their manifest); the lock is released then, and
      whenever this raises.

    Raises:
      RunLockedError: another process holds the directory (nothing was read or written).
      RunRefusedError: it holds a finished run of another identity, or files no run recorded.
      CorruptRunError: it holds this finished run, but a file does not match the manifest;
        or a marker lists a file outside the directory (nothing is touched).
    """
    run_dir = Path(run_dir)
    held = held if held is not None else lock(run_dir)
    try:
        return _begin(run_dir, ident, held, advice)
    except BaseException:
        held.abandon()
        raise


def _begin(run_dir: Path, ident: dict, held: DirectoryLock, advice: str) -> Run | None:
    state, marker = read_marker(run_dir)
    if state == "finished":
        assert marker is not None  # a finished run has its marker
        if same_identity(marker, ident):
            verify(run_dir)
            _clear_marker_leftovers(run_dir, state)
            held.abandon()
            return None
        raise RunRefusedError(
            f"{run_dir} holds a finished run of another config "
            f"({describe_difference(marker, ident)}); choose another output directory "
            f"({advice}) to keep both"
        )
    if state == "foreign":
        raise RunRefusedError(_foreign_message(run_dir))
    if state == "running":
        assert marker is not None  # a running run has its marker
        remove_run_files(run_dir, marker)
    _clear_marker_leftovers(run_dir, state)
    return Run(run_dir, ident, held=held)


def _clear_marker_leftovers(run_dir: Path, state: str) -> None:
    """Removes what a kill while writing a marker left (once the directory is ours to write,
    never on a refusal): cut-short marker writes, and the RUN.json of a run killed after its
    DONE.json was written (DONE.json wins)."""
    for path in run_dir.glob(".*.tmp"):
        if MARKER_TEMPORARY.match(path.name):
            path.unlink()
    if state == "finished":
        (run_dir / RUNNING).unlink(missing_ok=True)


def _foreign_message(run_dir: Path) -> str:
    names = _entries(run_dir)
    shown = ", ".join(names[:5]) + (f" (and {len(names) - 5} more)" if len(names) > 5 else "")
    return (
        f"{run_dir} holds files that no jaxcur run recorded ({shown}); "
        "choose another output directory, or move them away"
    )


def same_identity(marker: Mapping[str, Any], ident: Mapping[str, Any]) -> bool:
    return (
        marker.get("kind") == ident["kind"]
        and marker.get("stream") == ident.get("stream")
        and marker.get("config") == ident["config"]
    )


def remove_run_files(run_dir: Path, marker: Mapping[str, Any]) -> list[str]:
    """Removes an unfinished run's outputs (its manifest), any temporary file of the
    `atomic_path` pattern, the folders they leave empty, and its marker. Returns the names.
    """
    run_dir = Path(run_dir)
    removed = []
    for name in _manifest_names(marker):
        path = confined(run_dir, name)
        if path.is_file():
            path.unlink()
            removed.append(name)
    for name in _entries(run_dir):
        if TEMPORARY.match(Path(name).name):
            (run_dir / name).unlink()
            removed.append(name)
    for here, _, _ in sorted(os.walk(run_dir), key=lambda entry: -len(entry[0])):
        if Path(here) != run_dir and not any(Path(here).iterdir()):
            Path(here).rmdir()
    (run_dir / RUNNING).unlink(missing_ok=True)
    return removed


def reopen(
    run_dir: Path, marker: Mapping[str, Any], ident: dict, held: DirectoryLock | None = None
) -> Run:
    """Continues a run (running or finished) under `ident`, keeping its outputs: the
    finished marker, if any, is replaced by a running one with the same manifest. `held`:
    the directory's lock, taken before `marker` was read (else it is taken here)."""
    run = Run(run_dir, ident, _manifest_names(marker), held)
    (Path(run_dir) / DONE).unlink(missing_ok=True)
    return run


# ----- readers -------------------------------------------------------------------------------


def verify(run_dir: Path) -> dict:
    """The finished run's DONE.json, after checking every file in its manifest.

    Raises:
      CorruptRunError: no DONE.json, or a file is missing, of another size or another checksum,
        naming the file.
    """
    run_dir = Path(run_dir)
    state, marker = read_marker(run_dir)
    if state != "finished":
        raise CorruptRunError(f"{run_dir} holds no finished run (no {DONE})")
    assert marker is not None  # a finished run has its marker
    files = marker["files"]
    if not isinstance(files, dict):
        raise CorruptRunError(f"{run_dir / DONE} has no file checksums")
    for name, expected in files.items():
        path = run_dir / name
        if not path.is_file():
            raise CorruptRunError(f"{path} is missing (listed in {run_dir / DONE})")
        actual = file_record(path)
        if actual["size"] != expected.get("size") or actual["sha256"] != expected.get("sha256"):
            what = "size" if actual["size"] != expected.get("size") else "checksum"
            raise CorruptRunError(f"{path} does not match its {what} in {run_dir / DONE}")
    return marker


def add_outputs(run_dir: Path, outputs: Mapping[str, Callable[[Path], Any]], by: str) -> None:
    """Writes derived outputs (figures drawn from a finished run) into the run directory and
    enters them into its manifest, so they are verified and never left behind as strays.

    Args:
      outputs: name -> write(tmp_path).
      by: what drew them, recorded with each file.
    """
    run_dir = Path(run_dir)
    with lock(run_dir):
        marker = verify(run_dir)
        for name, write in outputs.items():
            name = output_name(name)
            path = confined(run_dir, name)
            write_atomic(path, write)
            marker["files"][name] = file_record(path) | {"by": by}
        write_json(run_dir / DONE, marker)


def finished_runs(root: Path) -> tuple[list[Path], list[Path]]:
    """The run directories under `root` (any depth, `root` itself included).

    Returns:
      (finished, unfinished): directories holding DONE.json, and those holding RUN.json
      only; each sorted naturally (2 before 10). Hidden folders are not searched.
    """
    finished, unfinished = [], []
    for here, dirs, files in os.walk(Path(root)):
        dirs[:] = [name for name in dirs if not name.startswith(".")]
        if DONE in files:
            finished.append(Path(here))
        elif RUNNING in files:
            unfinished.append(Path(here))
    return sorted(finished, key=natural_key), sorted(unfinished, key=natural_key)


def check_write(ok: bool, path: Path) -> None:
    """Raises OSError naming `path` if a writer that reports failure by its return value
    (OpenCV's `imwrite`, `VideoWriter.isOpened`) failed."""
    if not ok:
        raise OSError(f"could not write {path} (disk full, or no such folder?)")


def main(argv: list[str] | None = None) -> int:
    """`python -m jaxcur.io.store DIR [DIR ...]`: verifies run directories (exit 2 on the first
    that is unfinished or damaged, naming the file)."""
    import argparse
    import sys

    parser = argparse.ArgumentParser(
        prog="python -m jaxcur.io.store",
        description="Verifies run directories against their manifests (jaxcur-runs lists them).",
    )
    parser.add_argument("dirs", nargs="+", help="run directories (each holding DONE.json)")
    dirs = parser.parse_args(sys.argv[1:] if argv is None else argv).dirs
    for run_dir in dirs:
        try:
            done = verify(Path(run_dir))
        except CorruptRunError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        print(f"{run_dir}: a finished {done['kind']} run, {len(done['files'])} files verified")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
