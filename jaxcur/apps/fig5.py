"""Reproduces the paper's Fig. 5: random vs optimistic initialization vs curiosity.

    python experiments/fig5.py                       # 3 methods x 500 seeds x 2000 steps
    python experiments/fig5.py seeds=50 steps=500 agent.gamma=0.5 hydra.run.dir=/tmp/run

Writes into the run directory: metrics.parquet (one row per method, seed and step),
curves.csv (mean and 95% interval per method and step), trace.parquet (the traced seeds'
tables, Fig. 7), fig5.png, config.yaml, meta.json (package versions, git commit, JAX backend,
wall time) and, last, DONE.json (the manifest: jaxcur.store). A directory holding another
run is refused with exit 2 before anything is written; one holding a killed run is cleared.

Sweeps run one job per combination of overrides (`-m`), one after another by default or
through a launcher: `hydra/launcher=joblib` (parallel processes on this machine),
`hydra/launcher=submitit_local`, or `hydra/launcher=slurm` (configs/hydra/launcher/slurm.yaml):

    python experiments/fig5.py -m agent.alpha=0.1,1,10
    python experiments/fig5.py -m hydra/launcher=joblib hydra.launcher.n_jobs=4 cores=2 \
        agent.alpha=0.1,1,10,100

`cores` is what one job may use of the machine: null (the default) = every core, one CPU
device per core; an integer n = n CPU devices, and XLA's Eigen kernels single-threaded
(XLA_FLAGS gets --xla_cpu_multi_thread_eigen=false), so parallel jobs on one machine do not
fight over the cores: keep n_jobs x cores <= the machine's cores. An XLA_FLAGS already
set in the environment that names the device count wins over `cores`.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import hydra
import jax
import pandas as pd
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from jaxcur import launch, plots, results, signals, stats, store
from jaxcur.config import ConfigError, ExperimentConfig, check_bool
from jaxcur.devices import use_host_cores
from jaxcur.experiment import run_batch
from jaxcur.numerics import NumericsError

log = logging.getLogger("fig5")


# Structured configs: Hydra checks every override against these at compose time, so a
# wrong type or an unknown key is rejected there, naming it; the value ranges are checked
# next by jaxcur.config's frozen configs, before any work starts.
@dataclass
class WorldSchema:
    n_blocks: int = 8
    max_height: Optional[int] = None  # noqa: UP045 (OmegaConf needs typing.Optional)


@dataclass
class AgentSchema:
    alpha: float = 1.0
    gamma: float = 0.9
    transition_lr: Optional[float] = None  # noqa: UP045 (OmegaConf needs typing.Optional)
    reward: str = "observed"
    lspi_max_iter: int = 50


@dataclass
class ObjectiveSchema:
    metric: str = "final_distance"
    method: Optional[str] = None  # noqa: UP045 (OmegaConf needs typing.Optional)


@dataclass
class Fig5Schema:
    world: WorldSchema = field(default_factory=WorldSchema)
    agent: AgentSchema = field(default_factory=AgentSchema)
    methods: list[str] = field(default_factory=lambda: ["random", "optimistic", "curiosity"])
    seeds: int = 500
    steps: int = 2000
    seed: int = 0
    dtype: str = "float32"
    chunk: int = 250
    trace_seeds: list[int] = field(default_factory=lambda: [0])
    plugins: list[str] = field(default_factory=list)
    progress: Any = True  # checked as exactly true/false by `parse` (bool would take 'yes')
    cores: Optional[int] = None  # noqa: UP045 (OmegaConf needs typing.Optional)
    objective: ObjectiveSchema = field(default_factory=ObjectiveSchema)


ConfigStore.instance().store(name="fig5_schema", node=Fig5Schema)


OBJECTIVES = ("final_distance", "distance_auc")


@dataclass(frozen=True)
class Objective:
    """What the entry point returns (an Optuna search minimises it): the mean over seeds of
    `method`'s final distance, or of its distance's area under the curve over steps 1..T."""

    metric: str
    method: str

    @classmethod
    def of(cls, raw: dict, methods: tuple[str, ...]) -> Objective:
        metric, method = raw.get("metric"), raw.get("method")
        if metric not in OBJECTIVES:
            raise ConfigError(
                f"objective.metric={metric!r} is not allowed: expected one of {list(OBJECTIVES)}"
            )
        if method is None:
            if len(methods) != 1:
                raise ConfigError(
                    f"objective.method=null needs one method, but methods={list(methods)}: "
                    "name the method whose objective to return"
                )
            method = methods[0]
        if method not in methods:
            raise ConfigError(
                f"objective.method={method!r} is not allowed: expected one of the run's "
                f"methods {list(methods)}"
            )
        return cls(metric, method)

    def value(self, curves: pd.DataFrame) -> float:
        """From the run's curves (mean over seeds per step): the final mean, or the area
        under the mean curve over steps 1..T (= the mean of the seeds' areas)."""
        rows = curves[(curves["method"].astype(str) == self.method) & (curves["step"] >= 1)]
        rows = rows.sort_values("step")
        if self.metric == "final_distance":
            return float(rows["distance_mean"].iloc[-1])
        return float(stats.auc(rows["distance_mean"].to_numpy(), rows["step"].to_numpy()))


def parse(cfg: DictConfig) -> tuple[ExperimentConfig, bool, int | None, Objective]:
    """The typed config, the progress flag, the core count and the objective; raises
    ConfigError on any bad value."""
    raw = OmegaConf.to_container(cfg, resolve=True)
    progress = raw.pop("progress", True)
    check_bool("progress", progress)
    cores = raw.pop("cores", None)
    if cores is not None and (isinstance(cores, bool) or not isinstance(cores, int) or cores < 1):
        raise ConfigError(f"cores={cores!r} is not allowed: expected an integer >= 1 or null")
    objective = raw.pop("objective", None) or {"metric": "final_distance", "method": None}
    config = ExperimentConfig.from_dict(raw)
    methods = tuple(config.methods)
    if objective.get("method") is None and len(methods) > 1:  # a plain multi-method run
        objective = {**objective, "method": plots.default_method(list(methods))}
    return config, progress, cores, Objective.of(objective, methods)


def use_cores(cores: int | None) -> None:
    """Limits this process to `cores` CPU devices and single-threaded XLA kernels (None: one
    device per core, XLA's default threading). Call it before any JAX computation; once JAX
    has started (a later job of a sweep run in the same process) it has no effect."""
    use_host_cores(cores, single_thread=cores is not None)
    if cores is None:
        return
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
    return store.identity("fig5", signals.with_sources(dataclasses.asdict(config), config.methods))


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
    started = time.perf_counter()
    writer = store.begin(out_dir, identity(config))
    if writer is None:
        log.info("%s already holds this finished run; skipping it", out_dir)
        return pd.read_csv(out_dir / "curves.csv")
    frames, curves, traces = [], [], []
    for method in config.methods:
        log.info("%s: %d seeds x %d steps", method, config.seeds, config.steps)
        result = run_batch(config, method, progress=progress)
        frames.append(results.metrics_frame(method, result))
        curves.append(results.curves_frame(method, result))
        if config.trace_seeds:
            # A seed's run is the same alone as in the batch, so rerunning the traced seeds
            # gives their tables without storing them for every seed.
            seed_ids = list(config.trace_seeds)
            traced = run_batch(config, method, progress=False, seed_ids=seed_ids, trace=True)
            traces.append(results.tables_frame(method, seed_ids, traced))
        final = curves[-1].iloc[-1]
        log.info(
            "%s: distance at step %d = %.3f [%.3f, %.3f]",
            method,
            config.steps,
            final["distance_mean"],
            final["distance_lo"],
            final["distance_hi"],
        )
    metrics = pd.concat(frames, ignore_index=True)
    metrics["method"] = pd.Categorical(metrics["method"], categories=list(config.methods))
    curve_table = pd.concat(curves, ignore_index=True)
    writer.write("metrics.parquet", lambda tmp: metrics.to_parquet(tmp))
    writer.write("curves.csv", lambda tmp: curve_table.to_csv(tmp, index=False))
    if traces:
        trace = pd.concat(traces, ignore_index=True)
        trace["method"] = pd.Categorical(trace["method"], categories=list(config.methods))
        writer.write("trace.parquet", lambda tmp: trace.to_parquet(tmp))
    plots.save_png(plots.fig5(curve_table), writer.path("fig5.png"))
    results.finish_run(writer, config, started, overrides=overrides or [])
    log.info("wrote %s", out_dir)
    return curve_table


@hydra.main(version_base="1.3", config_path="../configs", config_name="fig5")
def main(cfg: DictConfig) -> float | None:
    """Runs the job; returns its objective (`Objective`: what an Optuna search minimises),
    or None for a multirun job that failed (the search records the trial as failed)."""
    logging.getLogger("jax._src.xla_bridge").setLevel(logging.WARNING)  # no TPU-probe noise
    with launch.job():
        try:
            config, progress, cores, objective = parse(cfg)
        except ConfigError as error:
            launch.stop(f"bad config: {error}")
        use_cores(cores)  # one CPU device per core (or `cores` of them); seeds split over them
        hydra_config = HydraConfig.get()
        out_dir = Path(hydra_config.runtime.output_dir)
        try:
            curves = run(config, out_dir, progress, list(hydra_config.overrides.task))
        except (store.RunRefusedError, store.CorruptRunError, NumericsError) as error:
            launch.stop(str(error))
        value = objective.value(curves)
        log.info("objective: %s of %s = %.6g", objective.metric, objective.method, value)
        return value
    return None


if __name__ == "__main__":
    main()
