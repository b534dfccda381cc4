"""jaxcur: learning-progress-driven artificial curiosity (Ngo et al., IJCNN 2012) in JAX.

The public API, what a notebook needs (docs/api.md):

- configs: `ExperimentConfig`, `WorldConfig`, `AgentConfig`, `from_mapping`, `ConfigError`;
- the engine: `make_run` (one seed, pure: `run(key, params)`), `run_batch` (seeds vmapped,
  host arrays back: `BatchResult`), `stream_batch` (the same, a chunk at a time), `seed_keys`,
  `agent_params`, and the vectorized sweep `grid_points` / `run_grid`;
- the signals: `signals` (the registry: `signals.register`, `signals.names()`, ...);
- the results store's reader: `finished_runs`, `verify`, `read_parquet`, `read_table`;
- the NumPy reference: `replay`.

Names load on first use (PEP 562), so `import jaxcur.core` stays JAX-and-NumPy only and
`import jaxcur` costs nothing.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from jaxcur.analysis.frames import read_table
    from jaxcur.config import ExperimentConfig, from_mapping, grid_points
    from jaxcur.core import signals
    from jaxcur.core.checks import ConfigError
    from jaxcur.core.params import AgentConfig, AgentParams, WorldConfig, agent_params
    from jaxcur.engine.experiment import (
        BatchResult,
        make_run,
        run_batch,
        seed_keys,
        stream_batch,
    )
    from jaxcur.engine.sweep import run_grid
    from jaxcur.io.files import read_parquet
    from jaxcur.io.store import finished_runs, verify
    from jaxcur.reference import replay

_API = {  # name -> the module that defines it (a module's own name: the module itself)
    "ExperimentConfig": "jaxcur.config",
    "from_mapping": "jaxcur.config",
    "grid_points": "jaxcur.config",
    "ConfigError": "jaxcur.core.checks",
    "WorldConfig": "jaxcur.core.params",
    "AgentConfig": "jaxcur.core.params",
    "AgentParams": "jaxcur.core.params",
    "agent_params": "jaxcur.core.params",
    "make_run": "jaxcur.engine.experiment",
    "run_batch": "jaxcur.engine.experiment",
    "BatchResult": "jaxcur.engine.experiment",
    "seed_keys": "jaxcur.engine.experiment",
    "stream_batch": "jaxcur.engine.experiment",
    "run_grid": "jaxcur.engine.sweep",
    "signals": "jaxcur.core.signals",
    "finished_runs": "jaxcur.io.store",
    "verify": "jaxcur.io.store",
    "read_parquet": "jaxcur.io.files",
    "read_table": "jaxcur.analysis.frames",
    "replay": "jaxcur.reference.replay",
}

__all__ = [  # every name of _API
    "AgentConfig",
    "AgentParams",
    "BatchResult",
    "ConfigError",
    "ExperimentConfig",
    "WorldConfig",
    "agent_params",
    "finished_runs",
    "from_mapping",
    "grid_points",
    "make_run",
    "read_parquet",
    "read_table",
    "replay",
    "run_batch",
    "run_grid",
    "seed_keys",
    "signals",
    "stream_batch",
    "verify",
]


def __getattr__(name: str) -> Any:
    """Imports a public name's module on first use."""
    where = _API.get(name)
    if where is None:
        raise AttributeError(f"module 'jaxcur' has no attribute {name!r}")
    module = importlib.import_module(where)
    value = module if where.rsplit(".", 1)[-1] == name else getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
