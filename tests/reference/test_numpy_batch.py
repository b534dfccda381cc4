"""The batched NumPy peer against the one-seed NumPy reference, draw for draw."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from jaxcur.core.params import AgentConfig
from jaxcur.engine.experiment import replay_draws, seed_keys
from jaxcur.reference import numpy_batch, replay

TRAJECTORY = ("state", "action", "outcome", "next_state")
SEEDS, STEPS = 6, 150
AGENTS = {
    "default": AgentConfig(),
    "expected": AgentConfig(reward="expected"),
    "lr0.1-gamma0.5-alpha0.3": AgentConfig(transition_lr=0.1, gamma=0.5, alpha=0.3),
}
DTYPES = ("float64", "float32")
CASES = [  # (method, agent, draws' dtype)
    ("random", "default", "float64"),
    ("random", "expected", "float32"),
    ("optimistic", "default", "float64"),
    ("optimistic", "expected", "float32"),
    ("curiosity", "default", "float64"),
    ("curiosity", "expected", "float64"),
    ("curiosity", "default", "float32"),
    ("curiosity", "lr0.1-gamma0.5-alpha0.3", "float64"),
]


@pytest.fixture(scope="module")
def draws() -> dict[str, dict[str, np.ndarray]]:
    """Stacked draws of SEEDS seeds, by dtype."""
    return {dtype: numpy_batch.stacked_draws(3, SEEDS, 8, STEPS, dtype) for dtype in DTYPES}


def seed_draws(stacked: dict[str, np.ndarray], i: int) -> dict[str, np.ndarray]:
    return {name: value[i] for name, value in stacked.items()}


def assert_replays(
    out: dict[str, np.ndarray],
    stacked: dict[str, np.ndarray],
    method: str,
    agent: AgentConfig,
    n_blocks: int = 8,
) -> None:
    """Every seed of `out` is `replay.run` on that seed's draws."""
    falls = 0
    for i in range(len(stacked["true_model"])):
        ref = replay.run(**seed_draws(stacked, i), method=method, agent=agent, n_blocks=n_blocks)
        for name in TRAJECTORY:
            np.testing.assert_array_equal(out[name][i], getattr(ref, name), err_msg=name)
        for name in ("distance", "margin_error"):
            np.testing.assert_allclose(out[name][i], getattr(ref, name), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(out["initial"][i], ref.initial, rtol=1e-12)
        falls += int(np.sum((ref.state > 0) & (ref.outcome < 0)))
    assert falls > 0, "the replay should exercise the falling rule"


@pytest.mark.parametrize("dtype", DTYPES)
def test_stacked_draws_are_replay_draws_stacked(
    dtype: str, draws: dict[str, dict[str, np.ndarray]]
) -> None:
    stacked = draws[dtype]
    keys = seed_keys(3, SEEDS)
    for i in (0, SEEDS - 1):
        with jax.enable_x64(dtype == "float64"):
            one = replay_draws(keys[i], 8, STEPS, dtype)
        assert set(stacked) == set(one)
        for name, value in one.items():
            assert stacked[name].dtype == value.dtype
            np.testing.assert_array_equal(stacked[name][i], value)


@pytest.mark.parametrize(("method", "agent", "dtype"), CASES)
def test_batch_replays_reference(
    method: str, agent: str, dtype: str, draws: dict[str, dict[str, np.ndarray]]
) -> None:
    out = numpy_batch.run(draws[dtype], method, AGENTS[agent])
    for name in (*TRAJECTORY, "distance", "margin_error"):
        assert out[name].shape == (SEEDS, STEPS)
    assert set(np.unique(out["outcome"])) == {-1, 1}
    assert_replays(out, draws[dtype], method, AGENTS[agent])


def test_towers_capped_below_n_blocks() -> None:
    """H = the true model's rows (world.max_height 3 in a 5-block world), as in the reference."""
    with jax.enable_x64(True):
        one_by_one = [replay_draws(key, 5, 120, "float64", 3) for key in seed_keys(1, 4)]
    stacked = {name: np.stack([d[name] for d in one_by_one]) for name in one_by_one[0]}
    out = numpy_batch.run(stacked, "curiosity", AgentConfig(), n_blocks=5)
    assert out["state"].max() < 3 and out["next_state"].max() == 3
    assert_replays(out, stacked, "curiosity", AgentConfig(), n_blocks=5)


@pytest.mark.parametrize("max_iter", [1, 2, 3, 50])
def test_policy_iteration_is_the_reference_per_seed(max_iter: int) -> None:
    """Seeds that converge early stop there; the others go on to the cap, each as alone."""
    rng = np.random.default_rng(max_iter)
    seeds, n = 64, 5
    probs = rng.dirichlet(np.ones(n + 1), (seeds, n + 1, 6))
    reward = rng.random((seeds, n + 1, 6))
    reward[:, n] = 0.0
    policy = rng.integers(0, 6, (seeds, n + 1))
    policy[: seeds // 2] = 0
    q, improved = numpy_batch.policy_iteration(probs, reward, 0.9, policy, max_iter)
    for i in range(seeds):
        q_ref, improved_ref = replay.policy_iteration(probs[i], reward[i], 0.9, policy[i], max_iter)
        np.testing.assert_array_equal(improved[i], improved_ref)
        np.testing.assert_allclose(q[i], q_ref, rtol=1e-12, atol=1e-14)


def test_bad_method_and_bad_sizes_raise(draws: dict[str, dict[str, np.ndarray]]) -> None:
    with pytest.raises(ValueError, match=r"'kl'.*random.*optimistic.*curiosity"):
        numpy_batch.run(draws["float64"], "kl", AgentConfig())
    with pytest.raises(ValueError, match="n_blocks=5"):
        numpy_batch.run(draws["float64"], "curiosity", AgentConfig(), n_blocks=5)


def test_rate_is_positive() -> None:
    assert numpy_batch.rate(SEEDS, STEPS) > 0  # the fixture's shapes: no new trace
