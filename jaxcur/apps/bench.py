"""Benchmarks the batch engine and prints a table, then one JSON line.

    jaxcur-bench                            # every method x {1..4096} seeds
    jaxcur-bench methods=[curiosity] seeds=[1024] steps=1000
    jaxcur-bench methods=[curiosity,info_gain,kl,error_reduction,count] seeds=[1024]
    jaxcur-bench quick=true                 # CI-sized, about a minute
    jaxcur-bench job=false                  # the cases only, not the default job cold and warm

Every key, its type and its default: jaxcur.config.BenchConfig.
"""

from __future__ import annotations

import json
import logging
from typing import Any, cast

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from jaxcur.analysis import benchmark
from jaxcur.apps import cli, launch
from jaxcur.config import BenchConfig, from_mapping
from jaxcur.config.hydra import schema
from jaxcur.core.checks import ConfigError
from jaxcur.io import store

log = logging.getLogger("bench")

# The schema is BenchConfig itself: Hydra checks every override's key and type against it at
# compose time (`steps=abc`, `stesp=10` are refused there, naming them); a key added with
# `+key=value` gets past Hydra, and `from_mapping` refuses it, then BenchConfig checks the
# ranges, before any work starts.
ConfigStore.instance().store(name="bench_schema", node=schema(BenchConfig))


def parse(cfg: DictConfig) -> dict:
    """The keyword arguments of `benchmark.run` (`BenchConfig.settings`); raises ConfigError,
    naming the key, the value and what is allowed, on any bad value."""
    return from_mapping(
        BenchConfig, cast(dict[str, Any], OmegaConf.to_container(cfg, resolve=True))
    ).settings()


@hydra.main(version_base="1.3", config_path="../configs", config_name="bench")
def hydra_main(cfg: DictConfig) -> None:
    launch.quiet_libraries()
    with launch.job():
        try:
            settings = parse(cfg)
        except ConfigError as error:
            launch.stop(f"bad config: {error}")
        from jaxcur.core import signals

        ident = store.identity("bench", signals.with_sources(settings, settings["methods"]))
        out_dir, writer = launch.begin(ident)
        if writer is None:
            log.info("%s already holds this finished benchmark; its figures:", out_dir)
            measured = json.loads((out_dir / "bench.json").read_text())
        else:
            measured = benchmark.run(**settings, log=log.info)
            writer.write_json("bench.json", measured)
            writer.finish()
        print(benchmark.table(measured["cases"]))
        if measured["job"] is not None:
            print(benchmark.job_table(measured["job"]))
        print(json.dumps(benchmark.summary(measured)))


def main() -> None:
    """The console script: `--help` answered at once (`cli.answer_help`), else Hydra's main."""
    cli.answer_help("bench", "bench")
    return launch.main(hydra_main)


if __name__ == "__main__":
    main()
