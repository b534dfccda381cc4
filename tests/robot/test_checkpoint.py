"""The checkpoint round trip: learner, world model and the stand-in's physics state."""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np
import pytest

from jaxcur.core.agent import make_agent
from jaxcur.core.params import AgentConfig, agent_params
from jaxcur.io import store
from jaxcur.robot import checkpoint
from jaxcur.robot.backends.sim import Sim
from jaxcur.robot.checkpoint import CHECKPOINT_NAME, Checkpoint
from jaxcur.robot.geometry import BLOCK_SIZE
from jaxcur.robot.pipeline.memory import BlockBelief, WorldModel


def test_sim_state_round_trip_restores_the_blocks() -> None:
    sim = Sim()
    try:
        saved = sim.get_state()
        before = sim.block_pose("red").position.copy()
        sim.set_block("red", 0.05, 0.05, BLOCK_SIZE / 2, 0.3)
        sim.settle(0.1)
        assert not np.allclose(sim.block_pose("red").position, before)
        sim.set_state(saved)
        np.testing.assert_array_equal(sim.block_pose("red").position, before)
        np.testing.assert_array_equal(sim.get_state(), saved)
    finally:
        sim.close()


def test_a_checkpoint_round_trip_gives_back_what_was_saved(tmp_path: Path) -> None:
    agent = make_agent(3, AgentConfig(), "curiosity", "float32")
    params = agent_params(AgentConfig(), "float32")
    state = agent.init(params)
    state = jax.tree.map(lambda leaf: leaf + 1 if leaf.dtype.kind == "f" else leaf, state)
    model = WorldModel(
        {
            "red": BlockBelief("red", 0.01, 0.02, 0.1, 1, None, True),
            "blue": BlockBelief("blue", 0.01, 0.021, 0.12, 2, "red", True),
        }
    )
    sim = Sim()
    try:
        physics = sim.get_state()
    finally:
        sim.close()
    writer = store.begin(tmp_path, store.identity("play", {"test": 1}))
    checkpoint.save(writer, Checkpoint(7, state, model, physics))
    loaded = checkpoint.load(tmp_path / CHECKPOINT_NAME, agent.init(params))
    assert loaded.step == 7 and loaded.model == model
    np.testing.assert_array_equal(loaded.physics, physics)
    for a, b in zip(jax.tree.leaves(loaded.agent_state), jax.tree.leaves(state), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert jax.tree.structure(loaded.agent_state) == jax.tree.structure(state)


def test_a_checkpoint_of_another_learner_layout_is_refused_naming_it(tmp_path: Path) -> None:
    """A learner kept as A^-1 [N, 7, 7] (before 2026-12-23) does not load as today's counts."""
    agent = make_agent(3, AgentConfig(), "curiosity", "float32")
    params = agent_params(AgentConfig(), "float32")
    state = agent.init(params)
    predictors = state.predictors
    writer = store.begin(tmp_path, store.identity("play", {"test": 1}))
    path = tmp_path / CHECKPOINT_NAME

    def saved(learner: object) -> None:
        checkpoint.save(
            writer, Checkpoint(2, state._replace(predictors=learner), WorldModel({}), np.zeros(0))
        )

    saved((np.zeros((3, 7, 7), np.float32), predictors.b))  # the old layout: A^-1 and b
    with pytest.raises(ValueError, match=r"holds 6 arrays of the learner where this version"):
        checkpoint.load(path, state)
    saved((np.zeros((3, 7, 7), np.float32), predictors.b, predictors.alpha))
    with pytest.raises(ValueError, match=r"agent_0 is \[3, 7, 7\] float32 where this version"):
        checkpoint.load(path, state)
