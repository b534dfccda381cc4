"""The checkpoint round trip: learner, world model and the stand-in's physics state."""

from __future__ import annotations

import json
import re
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxcur.core.agent import AgentState, make_agent
from jaxcur.core.params import AgentConfig, agent_params
from jaxcur.io import store
from jaxcur.robot import checkpoint
from jaxcur.robot.backends.sim import Sim
from jaxcur.robot.checkpoint import CHECKPOINT_NAME, Checkpoint, CheckpointError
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
    checkpoint.save(writer, Checkpoint(7, state, model, physics, "run-id", "log-digest"))
    loaded = checkpoint.load(tmp_path / CHECKPOINT_NAME, agent.init(params))
    assert loaded.step == 7 and loaded.model == model
    assert (loaded.run, loaded.log) == ("run-id", "log-digest")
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
            writer,
            Checkpoint(2, state._replace(predictors=learner), WorldModel({}), np.zeros(0), "", ""),
        )

    saved((np.zeros((3, 7, 7), np.float32), predictors.b))  # the old layout: A^-1 and b
    with pytest.raises(CheckpointError, match=r"holds 6 arrays of the learner where this version"):
        checkpoint.load(path, state)
    saved((np.zeros((3, 7, 7), np.float32), predictors.b, predictors.alpha))
    with pytest.raises(CheckpointError, match=r"agent_0 is \[3, 7, 7\] float32 where this version"):
        checkpoint.load(path, state)


def _saved(tmp_path: Path) -> tuple[Path, dict, AgentState]:
    """A checkpoint of a fresh learner, its arrays, and the template it loads with."""
    state = make_agent(3, AgentConfig(), "curiosity", "float32").init(
        agent_params(AgentConfig(), "float32")
    )
    writer = store.begin(tmp_path, store.identity("play", {"test": 1}))
    checkpoint.save(writer, Checkpoint(2, state, WorldModel({}), np.zeros(0), "id", "digest"))
    path = tmp_path / CHECKPOINT_NAME
    with np.load(path) as data:
        arrays = {name: data[name] for name in data.files}
    return path, arrays, state


def _meta(arrays: dict, drop: tuple[str, ...] = (), **changes: object) -> dict:
    """The checkpoint's arrays with its meta changed: keys `drop`ped, `changes` set."""
    meta = json.loads(str(arrays["meta"])) | changes
    return arrays | {"meta": np.array(json.dumps({k: meta[k] for k in meta if k not in drop}))}


@pytest.mark.parametrize(
    ("damage", "named"),
    [
        ("missing", r"cannot be read \(FileNotFoundError"),
        ("empty", r"cannot be read \(EOFError"),
        ("truncated", r"cannot be read \(BadZipFile"),
        ("garbage", r"cannot be read \(ValueError"),
        ("a folder", r"cannot be read \(IsADirectoryError"),
        ("no agent_3", r"cannot be read \(KeyError: 'agent_3 is not a file"),
        ("no meta", r"cannot be read \(KeyError: 'meta is not a file"),
        ("meta not JSON", r"cannot be used: its meta is not JSON"),
        ("meta a list", r"cannot be used: its meta is list, not a JSON object"),
        ("no run", r"its meta has no 'run' \(a jaxcur before 2026-12-23 did not record"),
        ("step -1", r"its meta's 'step' is -1, expected an integer >= 0"),
        ("step true", r"its meta's 'step' is True, expected an integer >= 0"),
        ("n_leaves text", r"its meta's 'n_leaves' is '6', expected an integer >= 0"),
        ("model a list", r"its meta's 'model' is \[\], expected a JSON object"),
        ("bad block", r"cannot be read \(TypeError: .*BlockBelief"),
    ],
)
def test_every_damaged_checkpoint_is_a_named_error(tmp_path: Path, damage: str, named: str) -> None:
    path, arrays, state = _saved(tmp_path)
    rewrite = {
        "no agent_3": {k: v for k, v in arrays.items() if k != "agent_3"},
        "no meta": {k: v for k, v in arrays.items() if k != "meta"},
        "meta not JSON": arrays | {"meta": np.array("{step: 2")},
        "meta a list": arrays | {"meta": np.array("[2]")},
        "no run": _meta(arrays, drop=("run",)),
        "step -1": _meta(arrays, step=-1),
        "step true": _meta(arrays, step=True),
        "n_leaves text": _meta(arrays, n_leaves="6"),
        "model a list": _meta(arrays, model=[]),
        "bad block": _meta(arrays, model={"red": {"colour": "red", "size": 3}}),
    }
    if damage in rewrite:
        np.savez(path, **rewrite[damage])
    elif damage in ("missing", "a folder"):
        path.unlink()
        if damage == "a folder":
            path.mkdir()
    else:
        data = {"empty": b"", "garbage": b"not an archive at all"}
        path.write_bytes(data.get(damage, path.read_bytes()[:200]))
    with pytest.raises(CheckpointError, match=rf"^{re.escape(str(path))}:? .*{named}"):
        checkpoint.load(path, state)
