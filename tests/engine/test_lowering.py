"""The unrolled Threefry lowering (`jaxcur.engine.lowering`) draws the same bits as JAX's
default."""

from __future__ import annotations

import json
import subprocess
import sys

import jax
import jax.extend.random as jax_random
import jax.numpy as jnp
import numpy as np

from jaxcur.engine import experiment, lowering

ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))


def threefry_numpy(key: tuple[int, int], x1: np.ndarray, x2: np.ndarray) -> tuple:
    """Threefry-2x32 with 20 rounds (Salmon et al., SC 2011), in NumPy uint32."""
    mask = np.uint64(0xFFFFFFFF)
    k = [np.uint64(key[0]), np.uint64(key[1])]
    ks = [k[0], k[1], k[0] ^ k[1] ^ np.uint64(0x1BD11BDA)]
    x = [x1.astype(np.uint64), x2.astype(np.uint64)]
    x = [(x[0] + ks[0]) & mask, (x[1] + ks[1]) & mask]
    for block in range(5):
        for r in ROTATIONS[block % 2]:
            x[0] = (x[0] + x[1]) & mask
            x[1] = ((x[1] << np.uint64(r)) | (x[1] >> np.uint64(32 - r))) & mask
            x[1] = x[1] ^ x[0]
        x[0] = (x[0] + ks[(block + 1) % 3]) & mask
        x[1] = (x[1] + ks[(block + 2) % 3] + np.uint64(block + 1)) & mask
    return x[0].astype(np.uint32), x[1].astype(np.uint32)


def hash_jax(key: tuple[int, int], x1: np.ndarray, x2: np.ndarray) -> tuple:
    k1, k2 = jnp.uint32(key[0]), jnp.uint32(key[1])
    out = jax.jit(lambda a, b: jax_random.threefry2x32_p.bind(k1, k2, a, b))(x1, x2)
    return tuple(np.asarray(o) for o in out)


def test_unrolled_lowering_is_registered() -> None:
    assert lowering.unroll_threefry()


def test_known_answer() -> None:
    """Random123's known-answer vector for threefry2x32_20, through the compiled hash."""
    key = (0x13198A2E, 0x03707344)
    x1, x2 = np.array([0x243F6A88], np.uint32), np.array([0x85A308D3], np.uint32)
    expected = (np.array([0xC4923A9C], np.uint32), np.array([0x483DF7A0], np.uint32))
    for got in (hash_jax(key, x1, x2), threefry_numpy(key, x1, x2)):
        np.testing.assert_array_equal(got[0], expected[0])
        np.testing.assert_array_equal(got[1], expected[1])


def test_matches_numpy_threefry() -> None:
    rng = np.random.default_rng(0)
    x1, x2 = (rng.integers(0, 2**32, 257, dtype=np.uint32) for _ in range(2))
    key = (int(rng.integers(0, 2**32)), int(rng.integers(0, 2**32)))
    for got, want in zip(hash_jax(key, x1, x2), threefry_numpy(key, x1, x2), strict=True):
        np.testing.assert_array_equal(got, want)


DRAWS = """
import json, sys
import jax, numpy as np
{setup}
from jaxcur.engine import experiment
keys = experiment.seed_keys(3, 5)
draws = jax.jit(jax.vmap(lambda k: experiment.seed_draws(k, 8, 7, "float32")))(keys)
out = {{name: np.asarray(v).tobytes().hex() for name, v in draws.items()}}
uniform = jax.jit(lambda k: jax.random.uniform(k, (4,))).lower(jax.random.key(0))
out["rolled"] = "stablehlo.while" in uniform.as_text()
print(json.dumps(out))
"""


def test_engine_draws_equal_jax_default() -> None:
    """Every draw of the engine (seed keys, true models, step noise) compiled with the
    unrolled lowering equals the same draws in a process that keeps JAX's rolled one."""
    lowering.unroll_threefry()  # as make_run does (an import sets up nothing)
    keep_default = "import jaxcur.engine.lowering as l; l._state['done'] = True"
    out = subprocess.run(
        [sys.executable, "-c", DRAWS.format(setup=keep_default)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    default = json.loads(out.splitlines()[-1])
    assert default.pop("rolled")  # the other process did keep JAX's rolled loop
    uniform = jax.jit(lambda k: jax.random.uniform(k, (4,))).lower(jax.random.key(0))
    assert "stablehlo.while" not in uniform.as_text()  # and this one unrolls it
    keys = experiment.seed_keys(3, 5)
    draws = jax.jit(jax.vmap(lambda k: experiment.seed_draws(k, 8, 7, "float32")))(keys)
    assert set(default) == set(draws)
    for name, value in draws.items():
        assert np.asarray(value).tobytes().hex() == default[name], name
