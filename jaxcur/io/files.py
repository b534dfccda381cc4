"""Files written atomically (to a temporary name in the same folder, then renamed), so a
crash never leaves a half-written table behind, and read as one version.
"""

from __future__ import annotations

import contextlib
import errno
import io
import itertools
import json
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pandas loads slowly: imported where a table is read
    import pandas as pd


USER_ERRORS = (errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM, errno.EROFS)


class WriteError(OSError):
    """A file could not be written for a reason the user must fix (a full disk, no
    permission); the message names the file and what to do (`cannot_write`)."""


def cannot_write(path: str | os.PathLike, error: OSError) -> str:
    """What went wrong writing `path` and what to do, for a user (no traceback)."""
    code = error.errno
    if _disk_full(error):
        return (
            f"cannot write {path}: the disk is full (or over quota); free some space, or choose "
            "an output directory on another disk, and run the same command again"
        )
    if code in (errno.EACCES, errno.EPERM, errno.EROFS):
        why = "a read-only file system" if code == errno.EROFS else "permission denied"
        return (
            f"cannot write {path}: {why}; choose an output directory you can write to, "
            "or change its permissions"
        )
    return f"cannot write {path}: {error.strerror or error}"


def _disk_full(error: OSError) -> bool:
    """Whether `error` is a full disk or quota (pyarrow's IO errors carry no errno, only its
    text)."""
    return error.errno in (errno.ENOSPC, errno.EDQUOT) or "No space left" in str(error)


@contextlib.contextmanager
def naming(path: str | os.PathLike) -> Iterator[None]:
    """Turns a full disk or a permission error inside the block into a `WriteError` naming
    `path` (other errors pass unchanged)."""
    try:
        yield
    except WriteError:
        raise
    except OSError as error:
        if error.errno in USER_ERRORS or _disk_full(error):
            named = WriteError(cannot_write(path, error))
            named.errno = error.errno
            raise named from error
        raise


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yields a temporary path beside `path`; renames it onto `path` if the block succeeds.

    Raises:
      WriteError: the disk is full or the folder not writable, naming `path`.
    """
    path = Path(path)
    with naming(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
    try:
        with naming(path):
            yield Path(tmp)
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual mode
            os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_atomic(path: str | os.PathLike, write: Callable[[Path], Any]) -> None:
    """Calls `write(tmp_path)` and renames the result onto `path`."""
    with atomic_path(path) as tmp:
        write(tmp)


def read_parquet(path: str | os.PathLike, columns: list[str] | None = None) -> pd.DataFrame:
    """Reads a parquet file that a running job may be replacing (see `atomic_path`).

    `pandas.read_parquet(path)` looks up the file's size and then opens it; a rename in
    between gives it the old size with the new bytes ("Page was smaller than expected").
    Reading the bytes through one open file keeps them one version.
    """
    import pandas as pd

    with open(path, "rb") as handle:
        return pd.read_parquet(io.BytesIO(handle.read()), columns=columns)


def write_json(path: str | os.PathLike, data: Any) -> None:
    write_atomic(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2, default=str) + "\n"))


def natural_key(path: Path) -> list[tuple[int, int | str]]:
    """Sorts run directories as 0, 1, 2, ..., 10 rather than 0, 1, 10, 2."""
    key: list[tuple[int, int | str]] = []
    for part in path.parts:
        for digits, piece in itertools.groupby(part, str.isdigit):
            text = "".join(piece)
            key.append((0, int(text)) if digits else (1, text))
        key.append((2, ""))  # ends a part, so "a/b" sorts before "a0"
    return key
