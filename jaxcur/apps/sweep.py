"""A vectorized sweep: a grid of (alpha, gamma, transition_lr) x seeds in one jitted call.

    jaxcur-sweep
    jaxcur-sweep 'grid.alpha=[0.1,1,10]' 'grid.gamma=[0.9]' seeds=64 steps=2000
    jaxcur-sweep grid.gamma=null agent.gamma=0.5      # gamma not swept: agent.gamma holds it

Writes sweep.parquet into the run directory: one row per grid point, method and seed, with
the final distance, final margin error and the area under each curve; plus config.yaml
(with the grid), meta.json and, last, DONE.json (the manifest: jaxcur.io.store). The grid is
part of the run's identity: a finished directory of the same config and grid is skipped on
rerun, one of another is refused (exit 2) before anything is written.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import Any, cast

import hydra
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from jaxcur.apps import cli, launch
from jaxcur.config import SWEPT, ExperimentConfig, SweepConfig, from_mapping, grid_points
from jaxcur.config.hydra import schema
from jaxcur.core.checks import ConfigError
from jaxcur.engine import compile_cache
from jaxcur.engine.numerics import NumericsError
from jaxcur.io import store

# JAX and pandas are imported where the job uses them: `--help` and a refused config answer
# without them.

log = logging.getLogger("sweep")

# The schema is SweepConfig itself (as fig5's is Fig5Config): keys and types checked by Hydra
# when it composes, value ranges (every grid point's too) by SweepConfig before any work.
ConfigStore.instance().store(name="sweep_schema", node=schema(SweepConfig))


def parse(cfg: DictConfig) -> tuple[SweepConfig, list[dict]]:
    """The typed job config and its grid points; raises ConfigError on a bad value."""
    job = from_mapping(SweepConfig, cast(dict[str, Any], OmegaConf.to_container(cfg, resolve=True)))
    return job, grid_points(job.experiment, job.grid.items())


@hydra.main(version_base="1.3", config_path="../configs", config_name="sweep")
def hydra_main(cfg: DictConfig) -> None:
    logging.getLogger("jax._src.xla_bridge").setLevel(logging.WARNING)
    with launch.job():
        try:
            job, points = parse(cfg)
            compile_cache.enable(job.compile_cache)
        except ConfigError as error:
            launch.stop(f"bad config: {error}")
        from jaxcur.core import signals
        from jaxcur.engine.devices import use_host_cores

        use_host_cores()
        config, progress = job.experiment, job.progress
        grid = {key: list(values) for key, values in job.grid.items().items()}
        # The grid is part of what the run is: another grid is another run.
        plain = signals.with_sources(dataclasses.asdict(config), config.methods)
        ident = store.identity("sweep", plain | {"grid": grid})
        out_dir, writer = launch.begin(ident)
        if writer is None:
            log.info("%s already holds this finished sweep; skipping it", out_dir)
            return
        try:
            run(config, grid, points, writer, progress, list(HydraConfig.get().overrides.task))
        except NumericsError as error:
            launch.stop(str(error))


def run(
    config: ExperimentConfig,
    grid: dict,
    points: list[dict],
    writer: store.Run,
    progress: bool,
    overrides: list[str],
) -> None:
    """Runs every grid point of every method and writes sweep.parquet through `writer`."""
    import pandas as pd

    from jaxcur.analysis import sweep_tables
    from jaxcur.engine import sweep
    from jaxcur.io import provenance

    started = time.perf_counter()
    log.info("%d grid points x %d seeds x %d steps", len(points), config.seeds, config.steps)
    table = pd.concat(
        [
            sweep_tables.grid_frame(
                config, method, points, sweep.run_grid(config, method, points, progress)
            )
            for method in config.methods
        ],
        ignore_index=True,
    )
    writer.write("sweep.parquet", lambda tmp: table.to_parquet(tmp))
    provenance.finish_run(writer, config, started, grid=grid, overrides=overrides)
    summary = table.groupby(["method", *SWEPT], dropna=False)["final_distance"].mean()
    log.info("mean final distance:\n%s", summary.to_string())
    log.info("wrote %s", writer.dir)


def main() -> None:
    """The console script: `--help` answered at once (`cli.answer_help`), else Hydra's main."""
    cli.answer_help("sweep", "sweep")
    return hydra_main()


if __name__ == "__main__":
    main()
