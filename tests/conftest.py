"""Shared fixtures: every check that takes `maybe_jit` runs jitted and not jitted (STYLE).

The session's entry points (run in subprocesses) share one compile cache of their own, in a
temporary directory, so the tests neither read nor fill the user's ~/.cache/jaxcur/xla.
"""

import os
import tempfile

import jax
import pytest

if "JAXCUR_COMPILE_CACHE" not in os.environ:
    os.environ["JAXCUR_COMPILE_CACHE"] = tempfile.mkdtemp(prefix="jaxcur-test-cache-")


def _identity(fn):
    return fn


@pytest.fixture(params=[jax.jit, _identity], ids=["jit", "nojit"])
def maybe_jit(request):
    """Wraps a function in jax.jit, or leaves it as it is."""
    return request.param
