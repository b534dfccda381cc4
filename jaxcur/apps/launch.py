"""What every Hydra entry point (jaxcur.apps) shares at its edge: stopping on an error.

A single run that cannot go on prints the reason and exits with code 2. In a multirun
(`-m`), the same error fails only its own job: the job records it and returns, the other
jobs run, and `FailedJobs` (a Hydra callback every config installs) lists the failed jobs
at the end and exits 1. Hydra's own `sys.exit` inside a job would end the whole sweep.

A multirun in which no job wrote a run (every job refused, or skipped as already finished)
changes no file: `FailedJobs` puts back the `multirun.yaml` the sweeper rewrote and leaves
no record behind. Ctrl-C ends a run or a whole sweep at once with exit 130 (`INTERRUPTED`),
even where a library would swallow the KeyboardInterrupt: the runs it cut stay unfinished
(every file is written atomically) and the same command resumes them.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NoReturn

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig

from jaxcur.io import store
from jaxcur.io.files import WriteError, cannot_write, write_json

JOBS_DIR = ".jobs"  # in the sweep directory while it runs: one record per job
INTERRUPTED = 130  # the exit code of a run or sweep ended by Ctrl-C (128 + SIGINT)
log = logging.getLogger("jaxcur")
_interrupts: list[int] = []  # the Ctrl-Cs this process received (`catching_interrupts`)


class JobStoppedError(Exception):
    """Raised by `stop` in a multirun job, so the job's function returns at once."""


# libraries whose INFO lines are noise to a user: JAX's TPU probe, PyOpenGL's accelerate note
NOISY_LOGGERS = ("jax._src.xla_bridge", "OpenGL")


def quiet_libraries() -> None:
    """Keeps `NOISY_LOGGERS` below INFO: a run's log is its own lines."""
    for name in NOISY_LOGGERS:
        logging.getLogger(name).setLevel(logging.WARNING)


def in_multirun() -> bool:
    return HydraConfig.get().mode == RunMode.MULTIRUN


def stop(message: str, code: int = 2) -> NoReturn:
    """Ends this run for `message`: exit `code` in a single run; in a multirun, records the
    failure for `FailedJobs` and raises JobStoppedError (see `job`)."""
    if not in_multirun():
        print(f"error: {message}", file=sys.stderr)
        sys.exit(code)
    log.error("job %s failed: %s", HydraConfig.get().job.num, message)
    raise JobStoppedError(message)


def _record(error: str | None, wrote: bool) -> None:
    """This multirun job's record for `FailedJobs`: its error (None: done) and whether it
    wrote a run."""
    hydra = HydraConfig.get()
    record = {
        "job": hydra.job.num,
        "overrides": list(hydra.overrides.task),
        "error": error,
        "wrote": wrote,
    }
    write_json(Path(hydra.sweep.dir) / JOBS_DIR / f"{hydra.job.num}.json", record)


def begin(ident: dict) -> tuple[Path, store.Run | None]:
    """(the job's run directory, the Run to write through or None if it holds this finished
    run); a directory that holds another run, or a damaged one, stops the job (`stop`)."""
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        return out_dir, store.begin(out_dir, ident)
    except (store.RunRefusedError, store.CorruptRunError) as error:
        stop(str(error))


@contextlib.contextmanager
def job() -> Iterator[None]:
    """`with job():` around a Hydra task's body.

    A `stop` inside a multirun job ends only that job (the task returns; Hydra counts it
    done, `FailedJobs` reports it). A full disk or a permission error stops the job naming
    the file (`WriteError`). A Ctrl-C ends the process (`interrupted`).
    """
    opened = store.Run.opened
    error: str | None = None
    with catching_interrupts():
        try:
            try:
                yield
            except WriteError as failed:
                stop(f"{failed}; the run stays unfinished")
        except JobStoppedError as stopped:
            error = str(stopped)
        except KeyboardInterrupt:
            interrupted()
        if _interrupts:  # a Ctrl-C that something on the way swallowed
            interrupted()
    if in_multirun():
        _record(error, wrote=store.Run.opened > opened)


@contextlib.contextmanager
def catching_interrupts() -> Iterator[None]:
    """Within the block, this process's Ctrl-Cs are counted (and raise KeyboardInterrupt, as
    Python's default handler does), so that one swallowed on the way still ends the run."""

    def on_interrupt(signum: int, frame: Any) -> None:
        _interrupts.append(signum)
        raise KeyboardInterrupt

    main_thread = threading.current_thread() is threading.main_thread()
    if not main_thread or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield  # not ours to set (a worker thread, or already counted by an outer block)
        return
    signal.signal(signal.SIGINT, on_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def main(hydra_main: Callable[[], Any]) -> Any:
    """Runs a console script's Hydra main; a Ctrl-C outside any job (a launcher waiting on
    its workers) ends the process as one inside a job does (`interrupted`)."""
    with catching_interrupts():
        try:
            value = hydra_main()
        except KeyboardInterrupt:
            interrupted()
        if _interrupts:
            interrupted()
    return value


def interrupted() -> NoReturn:
    """Ends the process after a Ctrl-C: says what it left and exits `INTERRUPTED` at once.

    `os._exit`, not `sys.exit`: an interpreter shut down while XLA's threads still compile
    can crash; nothing is lost, as every file is written atomically and each run's marker
    says it is unfinished, and the kernel drops the directory locks.
    """
    print(
        "interrupted (Ctrl-C): the runs it cut are unfinished; the same command resumes them",
        file=sys.stderr,
    )
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(INTERRUPTED)


def job_records(sweep_dir: Path) -> list[dict]:
    """The records of this multirun's jobs (`job`), by job number."""
    folder = Path(sweep_dir) / JOBS_DIR
    return sorted(
        (json.loads(path.read_text()) for path in folder.glob("*.json")),
        key=lambda record: record["job"],
    )


def wrote_nothing(records: list[dict]) -> bool:
    """Whether no job of a multirun (its `job_records`) wrote a run (each refused, or
    skipped as finished)."""
    return not any(record["wrote"] for record in records)


class FailedJobs(Callback):
    """Hydra callback: after a multirun, lists the jobs that failed and exits 1; a multirun
    that wrote no run leaves the sweep directory as it found it."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        make_folder(Path(config.hydra.run.dir))

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        shutil.rmtree(sweep_dir / JOBS_DIR, ignore_errors=True)
        self.folders = folders(sweep_dir)
        saved = sweep_dir / "multirun.yaml"
        self.saved = (saved.read_bytes(), saved.stat()) if saved.is_file() else None
        make_folder(sweep_dir)  # a sweeper's storage may live there

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        records = job_records(sweep_dir)
        shutil.rmtree(sweep_dir / JOBS_DIR, ignore_errors=True)
        if wrote_nothing(records):
            self._put_back(sweep_dir)
        if _interrupts:
            interrupted()
        records = [record for record in records if record["error"] is not None]
        if not records:
            return
        lines = [f"{len(records)} job(s) of this multirun failed:"]
        lines += [f"  job {r['job']} ({' '.join(r['overrides'])}): {r['error']}" for r in records]
        if is_search(config):  # a search records them as failed trials and goes on
            lines.append("(recorded as failed trials of the study; the search went on)")
            print("\n".join(lines), file=sys.stderr)
            return
        print("\n".join(lines), file=sys.stderr)
        sys.exit(1)

    def _put_back(self, sweep_dir: Path) -> None:
        """The sweep directory as this multirun found it: its multirun.yaml, or none."""
        saved = sweep_dir / "multirun.yaml"
        if self.saved is not None:
            data, stat = self.saved
            saved.write_bytes(data)
            os.utime(saved, ns=(stat.st_atime_ns, stat.st_mtime_ns))
        else:
            saved.unlink(missing_ok=True)
        for folder in sorted(folders(sweep_dir) - self.folders, key=lambda p: -len(p.parts)):
            if not any(folder.iterdir()):  # the jobs' folders, made by Hydra, left empty
                folder.rmdir()


def make_folder(folder: Path) -> None:
    """Makes the folder Hydra is about to make, or ends the process with exit 2 naming it
    and what to do (a read-only or full disk): Hydra would print a bare OSError."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        print(f"error: {cannot_write(folder, error)}", file=sys.stderr)
        sys.exit(2)


def folders(root: Path) -> set[Path]:
    """`root` and every folder under it (none if it does not exist)."""
    if not root.is_dir():
        return set()
    return {root} | {Path(here) / name for here, dirs, _ in os.walk(root) for name in dirs}


class StudySummary(Callback):
    """Hydra callback (jaxcur-fig5 and jaxcur-sweep): after a multirun, its finished runs are
    aggregated as `jaxcur-aggregate DIR` does, DIR the sweep directory: each comparable
    group's ranked summary is printed (the best configuration named by its parameters, with
    its interval and the paired difference to the runner-up) and written with the table and
    heatmaps into DIR/aggregate/. After an Optuna search, its top trials and its defaults run
    again on fresh seeds (`jaxcur.apps.reevaluate`). Runs before `FailedJobs` (Hydra ends
    callbacks in reverse order)."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        from jaxcur.apps import aggregate

        sweep_dir = Path(config.hydra.sweep.dir)
        records = job_records(sweep_dir)
        if wrote_nothing(records) and any(record["error"] for record in records):
            print("\n(no study summary: no job of this multirun ran)")
            return
        print(f"\n== the study: {aggregate.PROG} {sweep_dir}")
        if aggregate.main([str(sweep_dir)]):
            print("(no summary: see the error above)", file=sys.stderr)
        if is_search(config):
            from jaxcur.apps import reevaluate

            print("\n== the search's best trials and its defaults on fresh seeds")
            try:
                reevaluate.reevaluate(sweep_dir, reevaluate.job_config(config))
            except Exception as error:  # the search itself is done and stored: say why, go on
                print(f"(no re-evaluation: {type(error).__name__}: {error})", file=sys.stderr)


def is_search(config: DictConfig) -> bool:
    """Whether the multirun is an Optuna search (hydra/sweeper=optuna)."""
    return "optuna" in str(config.hydra.sweeper.get("_target_", "")).lower()
