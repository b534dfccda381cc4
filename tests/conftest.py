"""Shared fixtures: every check that takes `maybe_jit` runs jitted and not jitted (STYLE).

The session compiles each program once: `run_batch` keeps its jitted programs per process
(`jaxcur.engine.experiment.programs`), and JAX's persistent compile cache is on, in a
directory of the tests' own (JAXCUR_COMPILE_CACHE, default `.pytest_cache/xla` in the
checkout), shared by this process, the xdist workers and the entry points the tests start
as processes; the tests neither read nor fill the user's ~/.cache/jaxcur/xla.
"""

import os
from pathlib import Path

import jax
import pytest

from jaxcur.engine import compile_cache

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault(compile_cache.ENV, str(ROOT / ".pytest_cache" / "xla"))
os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco (robot tests)
compile_cache.enable()


def _identity(fn):
    return fn


@pytest.fixture(params=[jax.jit, _identity], ids=["jit", "nojit"])
def maybe_jit(request):
    """Wraps a function in jax.jit, or leaves it as it is."""
    return request.param
