"""The transition model of paper Eq. (1) (SPEC §2)."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxcur.core import transition

N_ACTIONS = 6


def random_transitions(rng: np.random.Generator, n_states: int, steps: int) -> np.ndarray:
    """(s, a, s') triples concentrated on a few pairs, so some pairs repeat often."""
    s = rng.integers(0, 3, steps)
    a = rng.integers(0, 2, steps)
    s_next = rng.integers(0, n_states, steps)
    return np.stack([s, a, s_next], axis=1)


def test_init_is_uniform():
    model = transition.init(5, N_ACTIONS)
    np.testing.assert_allclose(model.probs, np.full((5, N_ACTIONS, 5), 0.2), rtol=1e-7)
    np.testing.assert_array_equal(model.counts, np.zeros((5, N_ACTIONS)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_count_rate_gives_empirical_frequencies(maybe_jit, seed):
    rng = np.random.default_rng(seed)
    n_states = 5
    update = maybe_jit(transition.update)
    model = transition.init(n_states, N_ACTIONS)
    visits = np.zeros((n_states, N_ACTIONS, n_states))
    for s, a, s_next in random_transitions(rng, n_states, 40):
        model = update(model, s, a, s_next, jnp.float32(0.0))
        visits[s, a, s_next] += 1
    counts = visits.sum(axis=2)
    np.testing.assert_array_equal(model.counts, counts)
    tried = counts > 0
    np.testing.assert_allclose(
        np.asarray(model.probs)[tried],
        (visits / np.maximum(counts, 1)[..., None])[tried],
        rtol=1e-5,
        atol=1e-6,
    )
    np.testing.assert_array_equal(np.asarray(model.probs)[~tried], np.float32(1 / n_states))
    np.testing.assert_allclose(np.asarray(model.probs).sum(axis=2), 1.0, rtol=1e-5)
    assert np.all(np.asarray(model.probs) >= 0)


@pytest.mark.parametrize("mu", [0.0, 0.1, 0.5, 1.0])
def test_one_update_touches_one_row(maybe_jit, mu):
    rng = np.random.default_rng(1)
    n_states = 6
    probs = rng.dirichlet(np.ones(n_states), (n_states, N_ACTIONS)).astype(np.float32)
    counts = rng.integers(0, 4, (n_states, N_ACTIONS)).astype(np.int32)
    model = transition.TransitionModel(probs=jnp.asarray(probs), counts=jnp.asarray(counts))
    s, a, s_next = 3, 4, 1
    new = maybe_jit(transition.update)(model, s, a, s_next, jnp.float32(mu))
    rate = mu if mu > 0 else 1.0 / (counts[s, a] + 1)
    expected = probs.copy()
    expected[s, a] = (1 - rate) * probs[s, a] + rate * np.eye(n_states)[s_next]
    expected_counts = counts.copy()
    expected_counts[s, a] += 1
    np.testing.assert_array_equal(new.counts, expected_counts)
    np.testing.assert_allclose(new.probs, expected, rtol=1e-6, atol=1e-7)
    untouched = np.ones((n_states, N_ACTIONS), bool)
    untouched[s, a] = False
    np.testing.assert_array_equal(np.asarray(new.probs)[untouched], probs[untouched])


@pytest.mark.parametrize("mu", [0.1, 0.5])
@pytest.mark.parametrize("seed", [0, 1])
def test_constant_rate_is_the_explicit_recursion(maybe_jit, mu, seed):
    rng = np.random.default_rng(seed)
    n_states = 4
    update = maybe_jit(transition.update)
    model = transition.init(n_states, N_ACTIONS)
    expected = np.full((n_states, N_ACTIONS, n_states), 1.0 / n_states)
    for s, a, s_next in random_transitions(rng, n_states, 30):
        model = update(model, s, a, s_next, jnp.float32(mu))
        expected[s, a] = (1 - mu) * expected[s, a] + mu * np.eye(n_states)[s_next]
    np.testing.assert_allclose(model.probs, expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(model.probs).sum(axis=2), 1.0, rtol=1e-5)
