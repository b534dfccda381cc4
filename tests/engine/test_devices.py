"""Seeds spread over several CPU devices give the same bits as on one device."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from jaxcur.config import ExperimentConfig
from jaxcur.core.params import WorldConfig
from jaxcur.engine.experiment import run_batch

SCRIPT = """
import sys
import numpy as np
from jaxcur.engine.devices import use_host_cores
use_host_cores(2)
import jax
from jaxcur.config import ExperimentConfig
from jaxcur.core.params import WorldConfig
from jaxcur.engine.experiment import run_batch
assert len(jax.devices()) == 2, jax.devices()
from jaxcur.core.params import WorldConfig
config = ExperimentConfig(
    methods=("curiosity",), seeds=5, steps=120, chunk=50, world=WorldConfig(n_blocks=4)
)
result = run_batch(config, "curiosity", progress=False)
np.savez(sys.argv[1], initial=result.initial, **result.records._asdict())
"""


def test_two_devices_match_one(tmp_path: Path) -> None:
    out = tmp_path / "two.npz"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(out)], capture_output=True, text=True, env=env
    )
    assert done.returncode == 0, done.stderr
    two = np.load(out)
    config = ExperimentConfig(
        methods=("curiosity",), seeds=5, steps=120, chunk=50, world=WorldConfig(n_blocks=4)
    )
    one = run_batch(config, "curiosity", progress=False)
    np.testing.assert_array_equal(two["initial"], one.initial)
    for name, field in one.records._asdict().items():
        np.testing.assert_array_equal(two[name], field)
