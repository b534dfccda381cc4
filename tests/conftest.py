"""Shared fixtures: every check that takes `maybe_jit` runs jitted and not jitted (STYLE).

The session runs on one CPU device (XLA_FLAGS pinned before JAX starts, unless the
environment names a device count): an entry point run in-process (`tests.entry`) would
otherwise decide it for the whole session by which starts JAX first. Seeds give the same bits
on any device count (tests/engine/test_devices.py checks two, in a process of its own).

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

from jaxcur.engine import compile_cache, devices

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault(compile_cache.ENV, str(ROOT / ".pytest_cache" / "xla"))
os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco (robot tests)
compile_cache.enable()
devices.use_host_cores(1)
jax.devices()  # starts the backend now, with the flags above


def _identity(fn):
    return fn


@pytest.fixture(params=[jax.jit, _identity], ids=["jit", "nojit"])
def maybe_jit(request):
    """Wraps a function in jax.jit, or leaves it as it is."""
    return request.param
