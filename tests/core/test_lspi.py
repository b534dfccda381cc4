"""LSPI with a model (SPEC §2): the small value system against the general LSTDQ-model form,
policy iteration against value iteration and the NumPy reference, and compile-once."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcur.core import lspi
from jaxcur.core.constants import TIE_TOLERANCE
from jaxcur.reference import replay

N_ACTIONS = 6


def random_model(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """c with Dirichlet rows over heights 0..n, R random with the absorbing row at 0."""
    probs = rng.dirichlet(np.full(n + 1, 0.5), (n + 1, N_ACTIONS))
    reward = rng.uniform(0.0, 1.0, (n + 1, N_ACTIONS))
    reward[n] = 0.0
    return probs, reward


def absorbing_mdp(probs: np.ndarray, reward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The MDP the planner sees: height N absorbing with zero reward."""
    n = probs.shape[0] - 1
    p = probs.copy()
    p[n] = np.eye(n + 1)[n]
    r = reward.copy()
    r[n] = 0.0
    return p, r


def lstdq_model(probs, reward, policy, gamma) -> np.ndarray:
    """LSTDQ-model (Lagoudakis & Parr 2003) over all (N+1)*6 pairs, phi(s,a) = e_(s,a):
    A = sum phi (phi - gamma sum_s' P(s'|s,a) phi(s', pi(s')))^T, b = sum phi R, Q = A^-1 b."""
    p, r = absorbing_mdp(probs, reward)
    n_states = p.shape[0]
    dim = n_states * N_ACTIONS

    def phi(s, a):
        return np.eye(dim)[s * N_ACTIONS + a]

    a_mat = np.zeros((dim, dim))
    b = np.zeros(dim)
    for s in range(n_states):
        for a in range(N_ACTIONS):
            successor = sum(p[s, a, t] * phi(t, policy[t]) for t in range(n_states))
            a_mat += np.outer(phi(s, a), phi(s, a) - gamma * successor)
            b += phi(s, a) * r[s, a]
    return np.linalg.solve(a_mat, b).reshape(n_states, N_ACTIONS)


def value_iteration(probs, reward, gamma) -> np.ndarray:
    p, r = absorbing_mdp(probs, reward)
    q = np.zeros_like(r)
    for _ in range(100_000):
        q_new = r + gamma * p @ q.max(axis=1)
        if np.abs(q_new - q).max() < 1e-14:
            return q_new
        q = q_new
    raise AssertionError("value iteration did not converge")


@pytest.mark.parametrize("n", [1, 8])
@pytest.mark.parametrize("seed", [0, 1])
def test_solve_dominant_substochastic(maybe_jit, n, seed):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 1, (n, n))
    p *= rng.uniform(0.2, 1.0, (n, 1)) / p.sum(axis=1, keepdims=True)  # substochastic rows
    gamma = rng.uniform(0.5, 0.99)
    m = np.eye(n) - gamma * p
    b = rng.normal(size=n)
    with jax.enable_x64(True):
        x = maybe_jit(lspi.solve_dominant)(jnp.asarray(m), jnp.asarray(b))
    np.testing.assert_allclose(x, np.linalg.solve(m, b), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_solve_dominant_general_dominant_rows(maybe_jit, seed):
    rng = np.random.default_rng(seed)
    n = 8
    m = rng.normal(size=(n, n))
    np.fill_diagonal(m, 0.0)
    diagonal = np.abs(m).sum(axis=1) + rng.uniform(0.1, 1.0, n)
    np.fill_diagonal(m, diagonal * rng.choice([-1.0, 1.0], n))
    b = rng.normal(size=n)
    with jax.enable_x64(True):
        x = maybe_jit(lspi.solve_dominant)(jnp.asarray(m), jnp.asarray(b))
    np.testing.assert_allclose(x, np.linalg.solve(m, b), rtol=1e-10, atol=1e-12)


def gauss_jordan_entry_by_entry(m: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Gauss-Jordan elimination of one system in plain NumPy scalars, entry by entry, in the
    order `solve_dominant` does it: pivot row divided by the pivot, then subtracted."""
    n = m.shape[0]
    a = np.concatenate([m, b[:, None]], axis=1)
    for k in range(n):
        row = [a[k, j] / a[k, k] for j in range(n + 1)]
        column = [a[i, k] for i in range(n)]
        for i in range(n):
            for j in range(n + 1):
                a[i, j] = row[j] if i == k else a[i, j] - column[i] * row[j]
    return a[:, n]


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize(("n", "batch"), [(1, 3), (3, 250), (8, 128), (9, 5)])
def test_solve_dominant_has_the_bits_of_one_system_solved_alone(dtype, n, batch):
    """Only elementwise operations: each system of a batch gets the bits it gets alone, and
    those of plain scalar Gauss-Jordan (so a seed's plan cannot depend on its batch)."""
    rng = np.random.default_rng(n)
    p = rng.uniform(0, 1, (n, n, batch))
    p *= rng.uniform(0.2, 1.0, (n, 1, batch)) / p.sum(axis=1, keepdims=True)
    m = (np.eye(n)[:, :, None] - 0.95 * p).astype(dtype)
    b = rng.normal(size=(n, batch)).astype(dtype)
    with jax.enable_x64(dtype == "float64"):
        solve = jax.jit(lspi.solve_dominant)
        batched = np.asarray(solve(jnp.asarray(m), jnp.asarray(b)))
        for i in (0, batch - 1):
            alone = np.asarray(solve(jnp.asarray(m[..., i]), jnp.asarray(b[..., i])))
            np.testing.assert_array_equal(batched[:, i], alone)
            scalar = gauss_jordan_entry_by_entry(m[..., i], b[..., i])
            np.testing.assert_allclose(alone, scalar, rtol=1e-5 if dtype == "float32" else 1e-12)


@pytest.mark.parametrize("gamma", [0.0, 0.5, 0.99])
@pytest.mark.parametrize("seed", [0, 1])
def test_evaluate_is_the_general_lstdq_fixed_point(maybe_jit, gamma, seed):
    rng = np.random.default_rng(seed)
    n = 4
    probs, reward = random_model(rng, n)
    policy = rng.integers(0, N_ACTIONS, n + 1)
    expected = lstdq_model(probs, reward, policy, gamma)
    with jax.enable_x64(True):
        q = maybe_jit(lspi.evaluate)(
            jnp.asarray(probs), jnp.asarray(reward), jnp.asarray(policy, jnp.int32), gamma
        )
    assert q.shape == (n + 1, N_ACTIONS)
    np.testing.assert_allclose(q, expected, rtol=1e-9, atol=1e-10)
    np.testing.assert_array_equal(np.asarray(q)[n], np.zeros(N_ACTIONS))


@pytest.mark.parametrize("gamma", [0.0, 0.9])
@pytest.mark.parametrize("seed", [0, 1])
def test_plan_finds_the_optimal_q(maybe_jit, gamma, seed):
    rng = np.random.default_rng(seed)
    n = 4
    probs, reward = random_model(rng, n)
    start = rng.integers(0, N_ACTIONS, n + 1)
    with jax.enable_x64(True):
        plan = maybe_jit(lspi.plan)
        args = (jnp.asarray(probs), jnp.asarray(reward), jnp.asarray(gamma))
        result = plan(*args, jnp.asarray(start, jnp.int32), 50)
        q, policy = np.asarray(result.q), np.asarray(result.policy)
        np.testing.assert_allclose(q, value_iteration(probs, reward, gamma), atol=1e-9)
        rows = np.arange(n + 1)
        assert np.all(q[rows, policy] >= q.max(axis=1) - TIE_TOLERANCE)
        # Q is the value of the returned policy, not just of some earlier one.
        np.testing.assert_allclose(q, lstdq_model(probs, reward, policy, gamma), atol=1e-9)
        assert 1 <= int(result.iterations) <= 50

        warm = plan(*args, result.policy, 50)
        assert int(warm.iterations) == 1
        np.testing.assert_array_equal(warm.policy, policy)
        np.testing.assert_allclose(warm.q, q, atol=1e-12)

    q_ref, policy_ref = replay.policy_iteration(probs, reward, gamma, start, 50)
    np.testing.assert_allclose(q, q_ref, atol=1e-9)
    np.testing.assert_array_equal(policy, policy_ref)


def test_plan_respects_max_iter():
    rng = np.random.default_rng(3)
    n = 4
    probs, reward = random_model(rng, n)
    start = np.zeros(n + 1, np.int32)
    with jax.enable_x64(True):
        capped = jax.jit(lspi.plan, static_argnames="max_iter")(
            jnp.asarray(probs), jnp.asarray(reward), jnp.asarray(0.9), start, max_iter=1
        )
    assert int(capped.iterations) == 1
    # One evaluation of the start policy, then one improvement that is not evaluated.
    np.testing.assert_allclose(capped.q, lstdq_model(probs, reward, start, 0.9), atol=1e-9)
    assert np.any(np.asarray(capped.policy) != start)


def test_plan_compiles_once():
    chex.clear_trace_counter()

    @jax.jit
    @chex.assert_max_traces(n=1)
    def plan(probs, reward, gamma, policy):
        return lspi.plan(probs, reward, gamma, policy, 50)

    rng = np.random.default_rng(0)
    n = 4
    for gamma in [0.0, 0.5, 0.9]:
        probs, reward = random_model(rng, n)
        policy = rng.integers(0, N_ACTIONS, n + 1)
        result = plan(
            jnp.asarray(probs, jnp.float32),
            jnp.asarray(reward, jnp.float32),
            jnp.asarray(gamma, jnp.float32),
            jnp.asarray(policy, jnp.int32),
        )
        assert np.all(np.isfinite(np.asarray(result.q)))
    # The guard is live: a new shape would need a second trace.
    probs, reward = random_model(rng, n + 1)
    with pytest.raises(AssertionError):
        plan(
            jnp.asarray(probs, jnp.float32),
            jnp.asarray(reward, jnp.float32),
            jnp.asarray(0.9, jnp.float32),
            jnp.zeros(n + 2, jnp.int32),
        )
