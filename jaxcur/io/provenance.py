"""Where a result came from: the run's config, commit, packages and devices (meta.json)."""

from __future__ import annotations

import dataclasses
import os
import platform
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

if TYPE_CHECKING:  # annotations only: this module stays free of JAX
    from jaxcur.config import ExperimentConfig
    from jaxcur.io.store import Run
PACKAGES = ("jaxcur", "jax", "jaxlib", "numpy", "pandas", "pyarrow", "matplotlib", "hydra-core")


def git_commit(path: str | os.PathLike | None = None) -> str | None:
    """The commit of the checkout holding `path` (default: this package), '+dirty' if changed."""
    where = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=where,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return commit + ("+dirty" if dirty else "")


def package_versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def run_metadata(config: ExperimentConfig, wall_time_s: float) -> dict[str, Any]:
    """What it takes to know where a result came from."""
    import jax

    from jaxcur.core.constants import STREAM

    return {
        "stream": STREAM,  # the random stream's version (SPEC §1)
        "config": dataclasses.asdict(config),
        "git_commit": git_commit(),
        "packages": package_versions(),
        "jax_backend": jax.default_backend(),
        "devices": [str(device) for device in jax.devices()],
        "command": sys.argv,
        "wall_time_s": wall_time_s,
    }


def finish_run(writer: Run, config: ExperimentConfig, started: float, **extra: Any) -> None:
    """Ends a batch run (fig5, sweep) begun at `started` (`time.perf_counter()`): writes
    config.yaml (the run's identity config), meta.json (`run_metadata`, then `extra`'s keys)
    and, last, the store's DONE.json. Call it after every other output is in place."""
    writer.write_text("config.yaml", yaml.safe_dump(writer.identity["config"], sort_keys=False))
    wall_time_s = time.perf_counter() - started
    writer.write_json("meta.json", run_metadata(config, wall_time_s) | extra)
    writer.finish(wall_time_s=wall_time_s)
