"""The package in layers (docs/design.md): the core loads no config library, table or plot;
importing the engine changes nothing in JAX; an entry point loads JAX only when it runs.
The layers' import contract itself is checked by import-linter in `make lint`."""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys

import jaxcur

PROBE = """
import json, sys
def loaded(*names):
    return sorted({m.split(".")[0] for m in sys.modules} & set(names))
out = {}
import jaxcur.core.agent, jaxcur.core.signals, jaxcur.core.world, jaxcur.core.lspi
out["core"] = loaded("omegaconf", "hydra", "pandas", "matplotlib", "scipy", "yaml", "tqdm")
import jaxcur.config
out["config"] = loaded("omegaconf", "hydra", "pandas", "matplotlib")
import jaxcur.engine.experiment, jaxcur.engine.lowering
out["lowering_at_import"] = jaxcur.engine.lowering._state["done"]
for name in ("fig5", "sweep", "bench"):
    __import__(f"jaxcur.apps.{name}")
print(json.dumps(out))
"""

APP_PROBE = """
import json, sys
import jaxcur.apps.fig5, jaxcur.apps.sweep, jaxcur.apps.bench
print(json.dumps(sorted({m.split(".")[0] for m in sys.modules} & {"jax", "pandas", "matplotlib"})))
"""


def probe(code: str):
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(done.stdout.splitlines()[-1])


def test_the_core_and_config_load_no_config_library_table_or_plot() -> None:
    out = probe(PROBE)
    assert out["core"] == []
    assert out["config"] == []  # OmegaConf only in jaxcur.config.hydra
    assert out["lowering_at_import"] is False  # set up by make_run, not by an import


def test_an_entry_point_imports_jax_pandas_and_matplotlib_only_when_it_runs() -> None:
    assert probe(APP_PROBE) == []


def test_every_module_imports() -> None:
    """Every module of every layer imports (no circle hidden behind an import order)."""
    names = [m.name for m in pkgutil.walk_packages(jaxcur.__path__, "jaxcur.")]
    layers = {name.split(".")[1] for name in names}
    assert {"core", "config", "engine", "reference", "io", "analysis", "robot", "apps"} <= layers
    for name in names:
        __import__(name)


def test_the_public_api_names_what_it_exports() -> None:
    assert sorted(jaxcur.__all__) == sorted(jaxcur._API)
    for name in jaxcur.__all__:
        assert getattr(jaxcur, name) is not None
