"""`sampling.choose`, stream 2 (SPEC §1 "Random stream"): one uniform per choice, the
floor(u c)-th of the c candidates in index order; the references replay it."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcur.core import sampling
from jaxcur.reference import numpy_batch, replay


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_each_candidate_owns_an_equal_slice_of_the_unit_interval(dtype):
    mask = np.array([False, True, True, False, True, False, False, True, True])
    candidates = np.flatnonzero(mask)
    c = len(candidates)
    with jax.enable_x64(dtype == "float64"):
        choose = jax.jit(sampling.choose)
        for k, index in enumerate(candidates):
            for u in ((k + 0.001) / c, (k + 0.5) / c, (k + 0.999) / c):
                u = np.asarray(u, dtype)
                assert int(choose(jnp.asarray(mask), jnp.asarray(u))) == index
                assert replay.choose(mask, u) == index
                assert int(numpy_batch.choose(mask[None], u[None])[0]) == index


@pytest.mark.parametrize("c", [1, 3, 5, 6, 7, 54])
def test_the_largest_uniform_stays_on_the_last_candidate(c):
    """u = 1 - 2^-24 times c may round to c in float32: clamped to the last candidate."""
    mask = np.zeros(60, bool)
    mask[np.linspace(0, 59, c).astype(int)] = True
    u = np.float32(np.nextafter(np.float32(1), np.float32(0)))
    last = int(np.flatnonzero(mask)[-1])
    assert int(jax.jit(sampling.choose)(jnp.asarray(mask), jnp.asarray(u))) == last
    assert replay.choose(mask, u) == last
    assert int(numpy_batch.choose(mask[None], np.array([u]))[0]) == last


def test_choices_are_uniform_and_the_references_replay_them():
    """Over many draws every candidate is chosen about 1/c of the time, and both NumPy
    references make the same choice as the engine from the same uniform."""
    rng = np.random.default_rng(0)
    masks = rng.random((4000, 12)) < 0.4
    masks[:, 5] = True
    u = jax.random.uniform(jax.random.key(1), (4000,))
    chosen = np.asarray(jax.jit(jax.vmap(sampling.choose))(jnp.asarray(masks), u))
    u = np.asarray(u)
    assert masks[np.arange(4000), chosen].all()
    np.testing.assert_array_equal(chosen, numpy_batch.choose(masks, u))
    assert all(
        replay.choose(m, x) == c for m, x, c in zip(masks[:300], u[:300], chosen[:300], strict=True)
    )
    # candidate 5 is in every mask: its frequency is the mean of 1/c over the masks
    expected = np.mean(1.0 / masks.sum(axis=1))
    assert abs(np.mean(chosen == 5) - expected) < 4 * np.sqrt(expected / 4000)


def test_a_seed_chooses_the_same_alone_and_in_a_batch():
    """Trailing batch axes (the engine's seeds-last layout) give each column its own
    answer, the one it gets alone."""
    rng = np.random.default_rng(2)
    masks = rng.random((9, 33)) < 0.5
    masks[0] = True
    u = jnp.asarray(rng.random(33), jnp.float32)
    together = np.asarray(jax.jit(sampling.choose)(jnp.asarray(masks), u))
    alone = [int(sampling.choose(jnp.asarray(masks[:, i]), u[i])) for i in range(33)]
    np.testing.assert_array_equal(together, alone)
