"""Reproduces the paper's Fig. 5: random vs optimistic initialization vs curiosity.

    jaxcur-fig5                       # 3 methods x 500 seeds x 2000 steps
    jaxcur-fig5 seeds=50 steps=500 agent.gamma=0.5 hydra.run.dir=/tmp/run

Writes into the run directory: metrics.parquet (one row per method, seed and step),
curves.csv (mean and 95% interval per method and step), trace.parquet (the traced seeds'
tables, Fig. 7), fig5.png, config.yaml, meta.json (package versions, git commit, JAX backend,
wall time) and, last, DONE.json (the manifest: jaxcur.io.store). The tables are written a
chunk of steps at a time (`write_tables`), so memory does not grow with `steps`. A directory
holding another run, or a job whose tables would take more than `max_result_gb` or the free
disk (`check_room`), is refused with exit 2 before anything is written; a directory holding
a killed run is cleared.

Sweeps run one job per combination of overrides (`-m`), one after another by default or
through a launcher: `hydra/launcher=joblib` (parallel processes on this machine),
`hydra/launcher=submitit_local`, or `hydra/launcher=slurm` (configs/hydra/launcher/slurm.yaml):

    jaxcur-fig5 -m agent.alpha=0.1,1,10
    jaxcur-fig5 -m hydra/launcher=joblib hydra.launcher.n_jobs=4 cores=2 \
        agent.alpha=0.1,1,10,100

`cores` is what one job may use of the machine: null (the default) = every core, one CPU
device per core; an integer n = n CPU devices, and XLA's Eigen kernels single-threaded
(XLA_FLAGS gets --xla_cpu_multi_thread_eigen=false), so parallel jobs on one machine do not
fight over the cores: keep n_jobs x cores <= the machine's cores. An XLA_FLAGS already
set in the environment that names the device count wins over `cores`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import hydra
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from jaxcur.apps import cli, launch
from jaxcur.config import ExperimentConfig, Fig5Config, from_mapping
from jaxcur.config.hydra import schema
from jaxcur.core.checks import ConfigError
from jaxcur.engine import compile_cache
from jaxcur.engine.numerics import NumericsError
from jaxcur.io import store
from jaxcur.io.files import naming

if TYPE_CHECKING:
    import pandas as pd

# JAX, pandas and matplotlib are imported where the job uses them, so that `--help` and a
# refused config answer without loading them.

log = logging.getLogger("fig5")

# The schema is Fig5Config itself: Hydra checks every override's key and type against it
# when it composes, so a wrong type or an unknown key is refused there, naming it; the value
# ranges are checked next by Fig5Config (`parse`), before any work starts.
ConfigStore.instance().store(name="fig5_schema", node=schema(Fig5Config))


@dataclasses.dataclass(frozen=True)
class Objective:
    """What the entry point returns (an Optuna search minimises it): the mean over seeds of
    `method`'s final distance, or of its distance's area under the curve over steps 1..T."""

    metric: str  # one of config.OBJECTIVES
    method: str

    @classmethod
    def of(cls, config: Fig5Config) -> Objective:
        """`config.objective`, its method resolved: None is the run's only method or, of
        several, the one its figures show (`plots.default_method`)."""
        from jaxcur.analysis import plots

        method = config.objective.method
        if method is None:
            method = plots.default_method(list(config.methods))
        return cls(config.objective.metric, method)

    def value(self, curves: pd.DataFrame) -> float:
        """From the run's curves (mean over seeds per step): the final mean, or the area
        under the mean curve over steps 1..T (= the mean of the seeds' areas)."""
        from jaxcur.analysis import stats

        rows = curves[(curves["method"].astype(str) == self.method) & (curves["step"] >= 1)]
        rows = rows.sort_values("step")
        if self.metric == "final_distance":
            return float(rows["distance_mean"].iloc[-1])
        return float(stats.auc(rows["distance_mean"].to_numpy(), rows["step"].to_numpy()))


def parse(cfg: DictConfig) -> Fig5Config:
    """The typed job config of a composed Hydra config; raises ConfigError on a bad value."""
    return from_mapping(Fig5Config, cast(dict[str, Any], OmegaConf.to_container(cfg, resolve=True)))


def use_cores(cores: int | None) -> None:
    """Limits this process to `cores` CPU devices and single-threaded XLA kernels (None: one
    device per core, XLA's default threading). Call it before any JAX computation; once JAX
    has started (a later job of a sweep run in the same process) it has no effect."""
    from jaxcur.engine.devices import use_host_cores

    use_host_cores(cores, single_thread=cores is not None)
    if cores is None:
        return
    import jax

    if len(jax.devices()) != cores:
        log.warning(
            "cores=%d asked, but this process has %d CPU devices (set by XLA_FLAGS or an "
            "earlier job in the same process)",
            cores,
            len(jax.devices()),
        )


def identity(config: ExperimentConfig) -> dict:
    """The run's identity: its whole typed config (progress and cores only show or place it),
    and the source hash of every signal registered outside jaxcur (`signals.sources`)."""
    from jaxcur.core import signals
    from jaxcur.core.params import LATER_KEYS

    plain = signals.with_sources(dataclasses.asdict(config), config.methods)
    return store.identity("fig5", plain, later=LATER_KEYS)


def check_room(job: Fig5Config, out_dir: Path) -> None:
    """Refuses a job whose tables (`frames.result_size`) would take more than
    `max_result_gb`, or more than the disk holding `out_dir` has free, before any work.

    Raises:
      store.RunRefusedError: naming the estimate and what to change (nothing is written).
    """
    from jaxcur.analysis import frames

    size = frames.result_size(job.experiment)
    if size.bytes > job.max_result_gb * 1e9:
        raise store.RunRefusedError(
            f"this job's tables would take up to {size.describe()}, more than "
            f"max_result_gb={job.max_result_gb:g} allows: lower steps or seeds (or trace_seeds), "
            "or raise max_result_gb"
        )
    disk = out_dir.absolute()
    while not disk.exists():
        disk = disk.parent
    free = shutil.disk_usage(disk).free
    if size.bytes > free:
        raise store.RunRefusedError(
            f"this job's tables would take up to {size.describe()}, and {disk} has "
            f"{free / 1e9:.3g} GB free: free some space, choose another output directory "
            "(hydra.run.dir=... or hydra.sweep.dir=...), or lower steps or seeds"
        )


def run(
    config: ExperimentConfig, out_dir: Path, progress: bool = True, overrides: list | None = None
) -> pd.DataFrame:
    """Runs every method and writes the Fig. 5 outputs into `out_dir`; returns the curves.

    A directory that already holds the finished run of this config is left as it is, so a
    sweep started again with the same command redoes only the runs that did not finish.

    Raises:
      store.RunRefusedError: `out_dir` holds another run (nothing is written).
      store.CorruptRunError: it holds this run, but its files do not match their manifest.
      NumericsError: a number went wrong (nothing is marked finished).
    """
    import pandas as pd

    from jaxcur.analysis import plots
    from jaxcur.io import provenance

    started = time.perf_counter()
    writer = store.begin(out_dir, identity(config))
    if writer is None:
        log.info("%s already holds this finished run; skipping it", out_dir)
        return pd.read_csv(out_dir / "curves.csv")
    with writer:  # an error leaves the run unfinished, and its directory free
        curve_table = write_tables(writer, config, progress)
        plots.save_png(plots.fig5(curve_table), writer.path("fig5.png"))
        provenance.finish_run(writer, config, started, overrides=overrides or [])
    log.info("wrote %s", writer.dir)
    return curve_table


def write_tables(writer: store.Run, config: ExperimentConfig, progress: bool) -> pd.DataFrame:
    """Runs every method, writing metrics.parquet, curves.csv and trace.parquet a chunk of
    steps at a time (`experiment.stream_batch`), so memory holds one chunk's records whatever
    the steps; returns the curves (one row per method and step).

    The parquet files hold each chunk's rows by seed then step (`frames.read_table` reads
    them back in the order of one row per method, seed and step); curves.csv is in step order.
    """
    import pandas as pd

    from jaxcur.analysis import frames
    from jaxcur.engine.experiment import BatchResult, stream_batch

    curves: list[pd.DataFrame] = []
    with contextlib.ExitStack() as stack:
        metrics = frames.ParquetParts(
            stack.enter_context(writer.atomic("metrics.parquet")), writer.dir / "metrics.parquet"
        )
        stack.enter_context(metrics)
        curves_path = stack.enter_context(writer.atomic("curves.csv"))
        curves_file = stack.enter_context(open(curves_path, "w", newline=""))
        trace = None
        if config.trace_seeds:
            trace = frames.ParquetParts(
                stack.enter_context(writer.atomic("trace.parquet")), writer.dir / "trace.parquet"
            )
            stack.enter_context(trace)
        for method in config.methods:
            log.info("%s: %d seeds x %d steps", method, config.seeds, config.steps)

            def consume(piece: BatchResult, method: str = method) -> None:
                metrics.append(frames.metrics_frame(method, piece, config.methods))
                curve = frames.curves_frame(method, piece)
                with naming(writer.dir / "curves.csv"):
                    curve.to_csv(curves_file, header=not curves, index=False)
                curves.append(curve)
                if trace is not None:
                    seeds = list(config.trace_seeds)
                    trace.append(frames.tables_frame(method, seeds, piece, config.methods))

            # the traced seeds' tables come from the same program as everyone's records
            stream_batch(config, method, consume, progress=progress, trace=config.trace_seeds)
            final = curves[-1].iloc[-1]
            log.info(
                "%s: distance at step %d = %.3f [%.3f, %.3f]",
                method,
                config.steps,
                final["distance_mean"],
                final["distance_lo"],
                final["distance_hi"],
            )
    return pd.concat(curves, ignore_index=True)


@hydra.main(version_base="1.3", config_path="../configs", config_name="fig5")
def hydra_main(cfg: DictConfig) -> float | None:
    """Runs the job; returns its objective (`Objective`: what an Optuna search minimises),
    or None for a multirun job that failed (the search records the trial as failed)."""
    launch.quiet_libraries()
    with launch.job():
        try:
            job = parse(cfg)
            compile_cache.enable(job.compile_cache)
        except ConfigError as error:
            launch.stop(f"bad config: {error}")
        config, objective = job.experiment, Objective.of(job)
        use_cores(job.cores)  # one CPU device per core (or `cores` of them); seeds split over them
        hydra_config = HydraConfig.get()
        out_dir = Path(hydra_config.runtime.output_dir)
        try:
            check_room(job, out_dir)
            curves = run(config, out_dir, job.progress, list(hydra_config.overrides.task))
        except (store.RunRefusedError, store.CorruptRunError, NumericsError) as error:
            launch.stop(str(error))
        value = objective.value(curves)
        log.info("objective: %s of %s = %.6g", objective.metric, objective.method, value)
        return value
    return None


def main() -> float | None:
    """The console script: `--help` answered at once (`cli.answer_help`), else Hydra's main."""
    cli.answer_help("fig5", "fig5")
    return launch.main(hydra_main)


if __name__ == "__main__":
    main()
