"""What every Hydra entry point (jaxcur.apps) shares at its edge: stopping on an error.

A single run that cannot go on prints the reason and exits with code 2. In a multirun
(`-m`), the same error fails only its own job: the job records it and returns, the other
jobs run, and `FailedJobs` (a Hydra callback every config installs) lists the failed jobs
at the end and exits 1. Hydra's own `sys.exit` inside a job would end the whole sweep.
"""

from __future__ import annotations

import contextlib
import json
import logging
import shutil
import sys
from pathlib import Path
from typing import Any, NoReturn

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig

from jaxcur.io import store
from jaxcur.io.files import write_json

FAILED_DIR = ".failed_jobs"  # in the sweep directory: one record per failed job
log = logging.getLogger("jaxcur")


class JobStoppedError(Exception):
    """Raised by `stop` in a multirun job, so the job's function returns at once."""


def in_multirun() -> bool:
    return HydraConfig.get().mode == RunMode.MULTIRUN


def stop(message: str, code: int = 2) -> NoReturn:
    """Ends this run for `message`: exit `code` in a single run; in a multirun, records the
    failure for `FailedJobs` and raises JobStoppedError (see `job`)."""
    if not in_multirun():
        print(f"error: {message}", file=sys.stderr)
        sys.exit(code)
    hydra = HydraConfig.get()
    log.error("job %s failed: %s", hydra.job.num, message)
    record = {"job": hydra.job.num, "overrides": list(hydra.overrides.task), "error": message}
    write_json(Path(hydra.sweep.dir) / FAILED_DIR / f"{hydra.job.num}.json", record)
    raise JobStoppedError(message)


def begin(ident: dict) -> tuple[Path, store.Run | None]:
    """(the job's run directory, the Run to write through or None if it holds this finished
    run); a directory that holds another run, or a damaged one, stops the job (`stop`)."""
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        return out_dir, store.begin(out_dir, ident)
    except (store.RunRefusedError, store.CorruptRunError) as error:
        stop(str(error))


def job() -> contextlib.AbstractContextManager:
    """`with job():` around a Hydra task's body: a `stop` inside a multirun job ends only
    that job (the task returns; Hydra counts it done, `FailedJobs` reports it)."""
    return contextlib.suppress(JobStoppedError)


class FailedJobs(Callback):
    """Hydra callback: after a multirun, lists the jobs that failed and exits 1."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        shutil.rmtree(sweep_dir / FAILED_DIR, ignore_errors=True)
        sweep_dir.mkdir(parents=True, exist_ok=True)  # a sweeper's storage may live there

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        folder = Path(config.hydra.sweep.dir) / FAILED_DIR
        records = sorted(
            (json.loads(path.read_text()) for path in folder.glob("*.json")),
            key=lambda record: record["job"],
        )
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
