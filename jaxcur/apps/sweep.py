"""A vectorized sweep: a grid of (alpha, gamma, transition_lr) x seeds in one jitted call.

    jaxcur-sweep
    jaxcur-sweep 'grid.alpha=[0.1,1,10]' 'grid.gamma=[0.9]' seeds=64 steps=2000
    jaxcur-sweep grid.gamma=null agent.gamma=0.5      # gamma not swept: agent.gamma holds it

Writes into the run directory, as a fig5 run does:
- sweep.parquet: one row per grid point, method and seed, with the point's alpha, gamma and
  transition_lr (a null, the config's 1/n, is a null, not NaN), the final distance, final
  margin error and the area under each curve;
- curves.csv: each point's learning curves (mean over seeds and 95% interval per step);
- summary.csv: per method, every point ranked by mean final distance with its 95% bootstrap
  interval and its (paired) difference to the best; the best and the runner-up are logged;
- sweep.png (each point's distance curve, a panel a method), heatmap_final_distance.png and
  heatmap_distance_auc.png (one panel per method and value of a third swept key);
- config.yaml (with the grid), meta.json and, last, DONE.json (the manifest: jaxcur.io.store).

The grid is part of the run's identity: a finished directory of the same config and grid is
skipped on rerun, one of another is refused (exit 2) before anything is written.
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
from jaxcur.config import ExperimentConfig, SweepConfig, from_mapping, grid_points
from jaxcur.config.hydra import schema
from jaxcur.core.checks import ConfigError
from jaxcur.core.params import LATER_KEYS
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
    launch.quiet_libraries()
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
        ident = store.identity("sweep", plain | {"grid": grid}, later=LATER_KEYS)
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
    """Runs every grid point of every method and writes the sweep's outputs through `writer`
    (see the module docstring); the summary's best point per method is logged."""
    import pandas as pd

    from jaxcur.analysis import plots, sweep_tables
    from jaxcur.engine import sweep
    from jaxcur.io import provenance

    started = time.perf_counter()
    log.info("%d grid points x %d seeds x %d steps", len(points), config.seeds, config.steps)
    tables, curves = [], []
    for method in config.methods:
        built = sweep_tables.GridTables(config, method, points)  # a chunk at a time
        sweep.stream_grid(config, method, points, built, progress)
        tables.append(built.frame())
        curves.append(built.curves())
    table = pd.concat(tables, ignore_index=True)
    curve_table = pd.concat(curves, ignore_index=True)
    keys = list(grid)  # the swept keys, in SWEPT order
    summary = sweep_tables.summary(table, keys, "final_distance")
    writer.write("sweep.parquet", lambda tmp: table.to_parquet(tmp))
    writer.write("curves.csv", lambda tmp: curve_table.to_csv(tmp, index=False))
    writer.write("summary.csv", lambda tmp: summary.to_csv(tmp, index=False))
    plots.save_png(plots.sweep_curves(curve_table, keys), writer.path("sweep.png"))
    for value in ("final_distance", "distance_auc"):
        figure = plots.sweep_heatmaps(table, value)
        plots.save_png(figure, writer.path(f"heatmap_{value}.png"))
    provenance.finish_run(writer, config, started, grid=grid, overrides=overrides)
    lines = sweep_tables.summary_lines(summary, keys, "final distance")
    log.info("final distance, mean over seeds, 95%% bootstrap interval:\n  %s", "\n  ".join(lines))
    log.info("wrote %s", writer.dir)


def main() -> None:
    """The console script: `--help` answered at once (`cli.answer_help`), else Hydra's main."""
    cli.answer_help("sweep", "sweep")
    return launch.main(hydra_main)


if __name__ == "__main__":
    main()
