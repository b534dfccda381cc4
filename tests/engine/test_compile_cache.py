"""The persistent compile cache: where it goes, that a second run compiles nothing and gets
the same results, and that a bad setting stops a job before any work."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from jaxcur.core.checks import ConfigError
from jaxcur.engine import compile_cache
from tests import entry

# A small traced run in a fresh process with the cache in argv[1]; prints the cache events
# and a digest of the results.
PROBE = """
import hashlib, json, sys
import jax, numpy as np
from jaxcur.engine import compile_cache
from jaxcur.config import ExperimentConfig
from jaxcur.engine.experiment import run_batch
events = []
jax.monitoring.register_event_listener(lambda name, **kw: events.append(name))
compile_cache.enable(sys.argv[1])
from jaxcur.core.params import WorldConfig
config = ExperimentConfig(
    methods=("curiosity",), seeds=6, steps=40, chunk=20, world=WorldConfig(n_blocks=4)
)
result = run_batch(config, "curiosity", progress=False, trace=[0, 5])
digest = hashlib.sha256()
for leaf in jax.tree.leaves((result.initial, result.records, result.tables)):
    digest.update(np.ascontiguousarray(leaf).tobytes())
print(json.dumps({
    "misses": events.count("/jax/compilation_cache/cache_misses"),
    "hits": events.count("/jax/compilation_cache/cache_hits"),
    "digest": digest.hexdigest(),
}))
"""


def probe(cache: str) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", PROBE, cache], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow  # three fresh processes, each compiling or loading: ~20 s
def test_a_second_run_compiles_nothing_and_gives_the_same_results(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    cold = probe(str(cache))
    assert cold["misses"] > 0 and cold["hits"] == 0
    assert compile_cache.size_bytes(cache) > 0
    warm = probe(str(cache))
    assert warm["misses"] == 0 and warm["hits"] > 0
    assert warm["digest"] == cold["digest"]
    off = probe("off")
    assert off["misses"] == off["hits"] == 0 and off["digest"] == cold["digest"]


def test_the_setting_then_the_environment_then_the_default(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(compile_cache.ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compile_cache.resolve() == tmp_path / "xdg" / "jaxcur" / "xla"
    monkeypatch.setenv(compile_cache.ENV, str(tmp_path / "env"))
    assert compile_cache.resolve() == tmp_path / "env"
    assert compile_cache.resolve(str(tmp_path / "mine")) == tmp_path / "mine"
    assert compile_cache.resolve("off") is None
    monkeypatch.setenv(compile_cache.ENV, "off")
    assert compile_cache.resolve() is None


@pytest.mark.parametrize("bad", ["", "  ", 3])
def test_a_bad_setting_is_named(bad: object, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ConfigError, match="compile_cache="):
        compile_cache.resolve(bad)  # type: ignore[arg-type]
    monkeypatch.setenv(compile_cache.ENV, "")
    with pytest.raises(ConfigError, match=f"{compile_cache.ENV}=''"):
        compile_cache.resolve()


def test_a_cache_that_cannot_be_made_stops_the_job_first(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    done = entry.run(
        "fig5", f"compile_cache={blocker / 'cache'}", f"hydra.run.dir={tmp_path / 'run'}"
    )
    assert done.returncode == 2, done.stderr
    assert f"compile_cache: cannot create '{blocker / 'cache'}'" in done.stdout + done.stderr
    assert "compile_cache=off" in done.stdout + done.stderr
    assert not (tmp_path / "run" / "metrics.parquet").exists()


def test_the_cache_is_not_part_of_a_run() -> None:
    """Where programs are cached changes no result, so it is not part of a run's identity."""
    from jaxcur.config import Fig5Config, SweepConfig

    assert Fig5Config(compile_cache="off").experiment == Fig5Config().experiment
    assert SweepConfig(compile_cache="/x").experiment == SweepConfig().experiment
