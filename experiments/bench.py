"""Benchmarks the batch engine and prints a table, then one JSON line.

python experiments/bench.py                         # every method x {1..4096} seeds
python experiments/bench.py methods=[curiosity] seeds=[1024] steps=1000
python experiments/bench.py quick=true              # CI-sized, well under a minute
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from jaxcur import benchmark, results
from jaxcur.config import DTYPES, METHODS, ConfigError

log = logging.getLogger("bench")
QUICK = {
    "methods": ["curiosity"],
    "seeds": [64],
    "steps": 100,
    "repeats": 2,
    "reference_steps": 100,
}


def parse(cfg: DictConfig) -> dict:
    raw = OmegaConf.to_container(cfg, resolve=True)
    if raw.pop("quick"):
        raw |= QUICK
    for method in raw["methods"]:
        if method not in METHODS:
            raise ConfigError(f"methods={method!r} is not allowed: expected one of {list(METHODS)}")
    if not raw["seeds"] or any(not isinstance(n, int) or n < 1 for n in raw["seeds"]):
        raise ConfigError(f"seeds={raw['seeds']!r} is not allowed: expected integers >= 1")
    for key in ("steps", "repeats", "reference_steps"):
        if not isinstance(raw[key], int) or raw[key] < 1:
            raise ConfigError(f"{key}={raw[key]!r} is not allowed: expected an integer >= 1")
    if raw["dtype"] not in DTYPES:
        raise ConfigError(f"dtype={raw['dtype']!r} is not allowed: expected one of {list(DTYPES)}")
    if raw["devices"] is not None and (not isinstance(raw["devices"], int) or raw["devices"] < 1):
        raise ConfigError(f"devices={raw['devices']!r} is not allowed: null or an integer >= 1")
    return raw


@hydra.main(version_base="1.3", config_path="../configs", config_name="bench")
def main(cfg: DictConfig) -> None:
    logging.getLogger("jax._src.xla_bridge").setLevel(logging.WARNING)
    try:
        settings = parse(cfg)
    except ConfigError as error:
        log.error("bad config: %s", error)
        sys.exit(2)
    rows = benchmark.run(**settings, log=log.info)
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    results.write_json(out_dir / "bench.json", rows)
    print(benchmark.table(rows))
    print(json.dumps(benchmark.summary(rows)))


if __name__ == "__main__":
    main()
