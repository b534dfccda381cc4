"""A vectorized sweep: a grid of (alpha, gamma, transition_lr) x seeds in one jitted call.

    python experiments/sweep.py
    python experiments/sweep.py 'grid.alpha=[0.1,1,10]' 'grid.gamma=[0.9]' seeds=64 steps=2000

Writes sweep.parquet into the run directory: one row per grid point, method and seed, with
the final distance, final margin error and the area under each curve; plus config.yaml,
meta.json and the completion marker DONE.json. A finished directory is skipped on rerun.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import hydra
import pandas as pd
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from jaxcur import results, sweep
from jaxcur.config import ConfigError, ExperimentConfig
from jaxcur.devices import use_host_cores

log = logging.getLogger("sweep")


@hydra.main(version_base="1.3", config_path="../configs", config_name="sweep")
def main(cfg: DictConfig) -> None:
    logging.getLogger("jax._src.xla_bridge").setLevel(logging.WARNING)
    raw = OmegaConf.to_container(cfg, resolve=True)
    grid, progress = raw.pop("grid"), raw.pop("progress")
    try:
        if not isinstance(grid, dict) or not grid:
            raise ConfigError(f"grid={grid!r} is not allowed: expected keys {list(sweep.SWEPT)}")
        config = ExperimentConfig.from_dict(raw | {"trace_seeds": []})
        points = sweep.grid_points(config, grid)
    except ConfigError as error:
        log.error("bad config: %s", error)
        sys.exit(2)
    use_host_cores()
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        start = results.begin_run(out_dir, config)
    except FileExistsError as error:
        log.error("%s", error)
        sys.exit(2)
    if start is None:
        log.info("%s already holds this finished sweep; skipping it", out_dir)
        return
    log.info("%d grid points x %d seeds x %d steps", len(points), config.seeds, config.steps)
    table = pd.concat(
        [sweep.run_grid(config, method, points, progress) for method in config.methods],
        ignore_index=True,
    )
    results.write_atomic(out_dir / "sweep.parquet", lambda tmp: table.to_parquet(tmp))
    results.finish_run(out_dir, config, start, grid=grid)
    summary = table.groupby(["method", *sweep.SWEPT], dropna=False)["final_distance"].mean()
    log.info("mean final distance:\n%s", summary.to_string())
    log.info("wrote %s", out_dir)


if __name__ == "__main__":
    main()
