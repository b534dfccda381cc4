"""Benchmarks the batch engine and prints a table, then one JSON line.

python experiments/bench.py                         # every method x {1..4096} seeds
python experiments/bench.py methods=[curiosity] seeds=[1024] steps=1000
python experiments/bench.py methods=[curiosity,info_gain,kl,error_reduction,count] seeds=[1024]
python experiments/bench.py quick=true              # CI-sized, well under a minute
"""

from __future__ import annotations

import dataclasses
import json
import logging
from dataclasses import dataclass, field
from typing import Any, Optional

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from jaxcur import benchmark, launch, signals, store
from jaxcur.config import (
    DTYPES,
    ConfigError,
    _check_int,
    _fail,
    _is_int,
    check_bool,
    check_methods,
)

log = logging.getLogger("bench")
QUICK = {
    "methods": ["curiosity"],
    "seeds": [64],
    "steps": 100,
    "repeats": 2,
    "reference_steps": 100,
}


# Structured config: Hydra checks every override against it at compose time, so a wrong
# type or a misspelt key (`steps=abc`, `stesp=10`) is rejected there, naming it. Keys added
# with `+key=value` get past Hydra's check, so `parse` refuses any key not named here, and
# checks the values' ranges, before any work starts.
@dataclass
class BenchSchema:
    methods: list[str] = field(default_factory=lambda: ["curiosity", "optimistic", "random"])
    seeds: list[int] = field(default_factory=lambda: [1, 64, 256, 1024, 4096])
    steps: int = 1000
    dtype: str = "float32"
    repeats: int = 3
    reference_steps: int = 1000
    devices: Optional[int] = None  # noqa: UP045 (OmegaConf needs typing.Optional)
    # Any, not bool: OmegaConf's bool turns `yes`, `on` and 1 into true; parse wants exactly
    # true or false.
    quick: Any = False
    plugins: list[str] = field(default_factory=list)
    rounds: int = 1  # measure every case this often, alternating; report the median


ConfigStore.instance().store(name="bench_schema", node=BenchSchema)
KEYS = tuple(f.name for f in dataclasses.fields(BenchSchema))


def parse(cfg: DictConfig) -> dict:
    """The keyword arguments of `benchmark.run`; raises ConfigError, naming the key, the
    value and what is allowed, on any bad value."""
    raw = OmegaConf.to_container(cfg, resolve=True)
    for key in raw:
        if key not in KEYS:
            raise ConfigError(f"unknown config key {key!r}: allowed keys are {sorted(KEYS)}")
    for key in KEYS:
        if key not in raw:
            raise ConfigError(f"missing config key {key!r}: allowed keys are {sorted(KEYS)}")
    quick = raw.pop("quick")
    check_bool("quick", quick)
    check_methods(raw["methods"], raw["plugins"])
    seeds = raw["seeds"]
    if not isinstance(seeds, list) or not seeds or any(not _is_int(n) or n < 1 for n in seeds):
        _fail("seeds", seeds, "expected a non-empty list of integers >= 1")
    if len(set(seeds)) != len(seeds):
        _fail("seeds", seeds, "expected each seed count at most once")
    for key in ("steps", "repeats", "reference_steps", "rounds"):
        _check_int(key, raw[key], 1)
    if raw["dtype"] not in DTYPES:
        _fail("dtype", raw["dtype"], f"expected one of {list(DTYPES)}")
    devices = raw["devices"]
    if devices is not None and (not _is_int(devices) or devices < 1):
        _fail("devices", devices, "expected null (one per core) or an integer >= 1")
    if quick:
        raw |= QUICK
    return raw


@hydra.main(version_base="1.3", config_path="../configs", config_name="bench")
def main(cfg: DictConfig) -> None:
    logging.getLogger("jax._src.xla_bridge").setLevel(logging.WARNING)
    with launch.job():
        try:
            settings = parse(cfg)
        except ConfigError as error:
            launch.stop(f"bad config: {error}")
        ident = store.identity("bench", signals.with_sources(settings, settings["methods"]))
        out_dir, writer = launch.begin(ident)
        if writer is None:
            log.info("%s already holds this finished benchmark; its figures:", out_dir)
            rows = json.loads((out_dir / "bench.json").read_text())
        else:
            rows = benchmark.run(**settings, log=log.info)
            writer.write_json("bench.json", rows)
            writer.finish()
        print(benchmark.table(rows))
        print(json.dumps(benchmark.summary(rows)))


if __name__ == "__main__":
    main()
