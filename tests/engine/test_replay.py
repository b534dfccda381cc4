"""The JAX run replays the NumPy reference (jaxcur/reference/replay.py) draw for draw: the
same states, actions and outcomes, and the same metrics to 1e-9, for every built-in signal.

The paper's methods run in its world of 8 blocks; the other signals in 5 (the logic is the
same at any N, and N=5 compiles in about half the time), and some variants in 4 and 5.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

from jaxcur.config import ExperimentConfig
from jaxcur.core.params import AgentConfig, WorldConfig
from jaxcur.engine.experiment import replay_draws, run_batch, seed_keys
from jaxcur.reference import replay

TRAJECTORY = ("state", "action", "outcome", "next_state")
VARIANTS = {
    "random": ("random", AgentConfig(), 8),
    "optimistic": ("optimistic", AgentConfig(), 8),
    "curiosity": ("curiosity", AgentConfig(), 8),
    "curiosity-expected": ("curiosity", AgentConfig(reward="expected"), 5),
    "curiosity-lr0.1-gamma0.5": ("curiosity", AgentConfig(transition_lr=0.1, gamma=0.5), 8),
    "curiosity-n4-alpha0.3": ("curiosity", AgentConfig(alpha=0.3), 4),
    "info_gain": ("info_gain", AgentConfig(), 5),
    "kl": ("kl", AgentConfig(), 5),
    "kl-lr0.1": ("kl", AgentConfig(transition_lr=0.1), 5),
    "error_reduction": ("error_reduction", AgentConfig(), 5),
    "error_reduction-alpha0.3": ("error_reduction", AgentConfig(alpha=0.3), 4),
    "count": ("count", AgentConfig(), 5),
    "true_progress": ("true_progress", AgentConfig(), 5),
    "true_progress-alpha3": ("true_progress", AgentConfig(alpha=3.0, gamma=0.5), 4),
    "curiosity-n4-h3": ("curiosity", AgentConfig(), 4),  # the robot's world (max_height 3)
    "kl-n4-h3": ("kl", AgentConfig(), 4),
    # the robot-matched world (configs/robot_world.yaml): the floor admits action 0 only
    "curiosity-n4-h3-floor1": ("curiosity", AgentConfig(), 4),
    "optimistic-n4-floor2": ("optimistic", AgentConfig(), 4),
}
MAX_HEIGHT = {"curiosity-n4-h3": 3, "kl-n4-h3": 3, "curiosity-n4-h3-floor1": 3}  # else None
FLOOR_ACTIONS = {"curiosity-n4-h3-floor1": 1, "optimistic-n4-floor2": 2}  # else 6


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_jax_run_replays_reference(variant: str) -> None:
    method, agent, n_blocks = VARIANTS[variant]
    max_height = MAX_HEIGHT.get(variant)
    floor_actions = FLOOR_ACTIONS.get(variant, 6)
    config = ExperimentConfig(
        world=WorldConfig(n_blocks=n_blocks, max_height=max_height, floor_actions=floor_actions),
        agent=agent,
        methods=(method,),
        seeds=2,
        steps=300,
        seed=3,
        dtype="float64",
        chunk=128,
    )
    result = run_batch(config, method, progress=False)
    with jax.enable_x64(True):
        keys = seed_keys(config.seed, config.seeds)
        draws = [replay_draws(key, n_blocks, config.steps, "float64", max_height) for key in keys]
    falls = 0
    for i, seed_draws in enumerate(draws):
        ref = replay.run(
            **seed_draws,
            method=method,
            agent=agent,
            n_blocks=n_blocks,
            floor_actions=floor_actions,
        )
        for name in TRAJECTORY:
            np.testing.assert_array_equal(getattr(result.records, name)[i], getattr(ref, name))
        for name in ("distance", "margin_error"):
            np.testing.assert_allclose(
                getattr(result.records, name)[i], getattr(ref, name), rtol=1e-9, atol=1e-9
            )
        np.testing.assert_allclose(result.initial[i], ref.initial, rtol=1e-12)
        falls += np.sum((ref.state > 0) & (ref.outcome < 0))
        if max_height is not None:
            assert ref.state.max() < max_height and ref.next_state.max() == max_height
        on_floor = ref.action[ref.state == 0]
        assert on_floor.size and set(on_floor) <= set(range(floor_actions))
        assert floor_actions == 6 or ref.action[ref.state > 0].max() >= floor_actions
    assert falls > 0, "the replay should exercise the falling rule"
