"""The distance and margin-error metrics of SPEC §3."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxcur.core import metrics

INPUTS = np.concatenate([np.eye(6), np.ones((6, 1))], axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_distance_and_margin_error(maybe_jit, seed):
    rng = np.random.default_rng(seed)
    n = 5
    w = rng.normal(size=(n, 7)).astype(np.float32)
    u = rng.uniform(-1, 1, (n, 7)).astype(np.float32)
    w64, u64 = w.astype(np.float64), u.astype(np.float64)
    distance = sum(np.sum((w64[s] - u64[s]) ** 2) for s in range(n))
    margin_error = sum(
        (w64[s] @ INPUTS[a] - np.clip(u64[s] @ INPUTS[a], -1, 1)) ** 2
        for s in range(n)
        for a in range(6)
    )
    np.testing.assert_allclose(
        maybe_jit(metrics.distance)(jnp.asarray(w), jnp.asarray(u)), distance, rtol=1e-5
    )
    np.testing.assert_allclose(
        maybe_jit(metrics.margin_error)(jnp.asarray(w), jnp.asarray(u)), margin_error, rtol=1e-5
    )


def test_margin_error_ignores_the_unidentified_direction():
    # w = u + t d with d = (1, ..., 1, -1) has the same margins w . x_a as u, for every a.
    rng = np.random.default_rng(0)
    n, t = 4, 0.7
    u = rng.uniform(-0.5, 0.5, (n, 7))  # |u . x_a| <= 1, so clipping does nothing
    direction = np.append(np.ones(6), -1.0)
    w = u + t * direction
    np.testing.assert_allclose(metrics.margin_error(jnp.asarray(w), jnp.asarray(u)), 0, atol=1e-10)
    np.testing.assert_allclose(
        metrics.distance(jnp.asarray(w), jnp.asarray(u)), 7 * t**2 * n, rtol=1e-5
    )


def test_margin_error_targets_the_clipped_margin():
    # RLS converges to clip(u . x, -1, 1): a w with exactly those margins scores 0.
    u = np.zeros((1, 7))
    u[0, :6] = [3.0, -3.0, 0.5, -0.5, 1.5, 0.0]
    target = np.clip(u @ INPUTS.T, -1, 1)
    w = np.zeros((1, 7))
    w[0, :6] = target[0]
    np.testing.assert_allclose(metrics.margin_error(jnp.asarray(w), jnp.asarray(u)), 0, atol=1e-10)
    np.testing.assert_allclose(
        metrics.margin_error(jnp.asarray(u), jnp.asarray(u)), 4 + 4 + 0.25, rtol=1e-6
    )
