"""The console scripts run in this process, as their processes would run them.

`run("fig5", "seeds=3", ...)` is `jaxcur-fig5 seeds=3 ...`: the same `main`, the same
argv, Hydra's composition, launcher and callbacks included, with its exit code, stdout and
stderr (`Done`, shaped as `subprocess.CompletedProcess`). The process's imports and every
compiled program are shared with the rest of the session, so a run costs its work, not a
Python start, imports and compilation (tests keep real processes only where a process is
what is tested: exit by signal, kills and resumes, the console scripts themselves).

The environment, argv, working directory, the root logger's handlers (Hydra sets its own,
writing into the run's captured stdout) and the JAX compile-cache settings a run may change
are put back afterwards.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import importlib
import io
import logging
import os
import sys
import traceback
from collections.abc import Mapping
from pathlib import Path

import jax

# argparse mains take argv; the others are Hydra mains, which read sys.argv
ARGV_MAINS = ("aggregate", "compare", "figures")
CACHE_SETTINGS = ("jax_enable_compilation_cache", "jax_compilation_cache_dir")


@dataclasses.dataclass(frozen=True)
class Done:
    """What a run left: as `subprocess.CompletedProcess`."""

    args: tuple[str, ...]
    returncode: int
    stdout: str
    stderr: str


def _code(value: object) -> int:
    """A SystemExit's code as a process's exit status."""
    if value is None:
        return 0
    return value if isinstance(value, int) else 1


def run(
    name: str,
    *args: str | os.PathLike,
    env: Mapping[str, str | None] | None = None,
    cwd: str | os.PathLike | None = None,
) -> Done:
    """Runs `jaxcur-<name> args...` in this process, with `env`'s variables set (None: unset);
    an exception that escapes the app is exit status 1 with its traceback on stderr, as
    Python's own."""
    argv = [str(arg) for arg in args]
    module = importlib.import_module(f"jaxcur.apps.{name}")
    saved_env, saved_argv, saved_cwd = dict(os.environ), sys.argv, os.getcwd()
    saved_cache = {key: getattr(jax.config, key) for key in CACHE_SETTINGS}
    root = logging.getLogger()
    saved_logging = (list(root.handlers), root.level)
    # Hydra configures logging with logging.config.dictConfig, which closes every handler the
    # process has made (logging._handlerList): pytest's capture handlers too. Hide them from
    # it for the run; the run's own handlers are closed by the next run's dictConfig.
    saved_handler_list = logging._handlerList[:]  # type: ignore[attr-defined]
    del logging._handlerList[:]  # type: ignore[attr-defined]
    out, err = io.StringIO(), io.StringIO()
    for key, value in (env or {}).items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value
    sys.argv = [f"jaxcur-{name}", *argv]
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                result = module.main(argv) if name in ARGV_MAINS else module.main()
                code = result if isinstance(result, int) else 0
            except SystemExit as stop:
                code = _code(stop.code)
            except Exception:  # an uncaught error: the process would exit 1
                traceback.print_exc(file=err)
                code = 1
    finally:
        os.chdir(saved_cwd)
        sys.argv = saved_argv
        os.environ.clear()
        os.environ.update(saved_env)
        for key, value in saved_cache.items():
            jax.config.update(key, value)
        root.handlers[:], root.level = saved_logging  # Hydra's handlers wrote to `out`
        logging._handlerList[:0] = saved_handler_list  # type: ignore[attr-defined]
    return Done(tuple(argv), code, out.getvalue(), err.getvalue())


ROOT = Path(__file__).resolve().parents[1]


def snapshot(run_dir: Path) -> dict[str, str]:
    """Every file under `run_dir` (hidden ones too) with its SHA-256: equal snapshots,
    unchanged bytes."""
    return {
        path.relative_to(run_dir).as_posix(): hashlib.sha256(path.read_bytes()).hexdigest()
        for path in sorted(run_dir.rglob("*"))
        if path.is_file()
    }
