"""JAX's persistent compilation cache, on by default for every entry point.

A compiled program is written to disk keyed by its HLO, the XLA flags (so the CPU device
count), the backend and the jax/jaxlib versions; a later run of the same shapes, method and
flags loads it instead of compiling it. The cache changes no result: a loaded program is
the program XLA would have compiled.

Where it lives, first that applies:

1. the entry point's `compile_cache` key, when it is not "auto": a directory, or "off";
2. the environment variable JAXCUR_COMPILE_CACHE: a directory, or "off";
3. $XDG_CACHE_HOME/jaxcur/xla, else ~/.cache/jaxcur/xla.

The cache keeps at most MAX_BYTES; beyond that JAX deletes the least recently used entries.
Delete the directory at any time to empty it.
"""

from __future__ import annotations

import os
from pathlib import Path

from jaxcur.config import check_cache
from jaxcur.core.checks import ConfigError

ENV = "JAXCUR_COMPILE_CACHE"
OFF = "off"
AUTO = "auto"
MAX_BYTES = 2 * 1024**3  # least recently used entries are deleted beyond this


def default_dir() -> Path:
    """$XDG_CACHE_HOME/jaxcur/xla, else ~/.cache/jaxcur/xla."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "jaxcur" / "xla"


def resolve(setting: str = AUTO) -> Path | None:
    """The cache directory `setting` asks for (module docstring), or None for off.

    Raises:
      ConfigError: `setting` (or JAXCUR_COMPILE_CACHE) is not a string, or empty.
    """
    key = "compile_cache"
    if setting == AUTO:
        key, setting = ENV, os.environ.get(ENV, AUTO)
        if setting == AUTO:
            return default_dir()
    check_cache(setting, key)
    return None if setting == OFF else Path(setting).expanduser()


def enable(setting: str = AUTO) -> Path | None:
    """Turns JAX's persistent compilation cache on in `resolve(setting)` (or leaves it off),
    caching every program whatever its compile time or size. Call it before the first
    compilation; returns the directory, or None when off.

    Raises:
      ConfigError: a bad setting, or a directory that cannot be created.
    """
    import jax

    path = resolve(setting)
    if path is None:
        jax.config.update("jax_enable_compilation_cache", False)
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(
            f"compile_cache: cannot create {str(path)!r} ({error}); give another directory "
            f"(compile_cache=DIR or {ENV}=DIR) or switch it off (compile_cache={OFF})"
        ) from error
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    jax.config.update("jax_compilation_cache_max_size", MAX_BYTES)
    return path


def size_bytes(path: Path) -> int:
    """Bytes the cache in `path` holds now."""
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
