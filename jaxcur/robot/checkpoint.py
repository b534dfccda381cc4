"""The play loop's checkpoint: learner, world model and physics in one `checkpoint.npz`.

Arrays and JSON text only, loaded without pickle: the agent state's leaves
(`agent_0`, `agent_1`, ...), the backend's physics state (`physics`, empty on real hardware)
and `meta` (the step, the world model and the number of leaves). The loop writes it
atomically after each interaction's log row, so a resumed run starts where it stopped.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcur.core.agent import AgentState
from jaxcur.io import store
from jaxcur.robot.pipeline.memory import WorldModel

CHECKPOINT_NAME = "checkpoint.npz"


@dataclasses.dataclass(frozen=True, eq=False)
class Checkpoint:
    """What a resumed run needs: the interactions done, the learner, memory, the physics."""

    step: int
    agent_state: AgentState
    model: WorldModel
    physics: np.ndarray  # the backend's `get_state()`; empty on real hardware


def save(writer: store.Run, checkpoint: Checkpoint) -> None:
    """Writes `checkpoint.npz` atomically through the run's writer."""
    leaves = jax.tree.leaves(checkpoint.agent_state)
    meta = {"step": checkpoint.step, "model": checkpoint.model.to_dict(), "n_leaves": len(leaves)}
    arrays: dict[str, Any] = {f"agent_{i}": np.asarray(leaf) for i, leaf in enumerate(leaves)}
    arrays["physics"] = np.asarray(checkpoint.physics)
    arrays["meta"] = np.array(json.dumps(meta))
    with writer.atomic(CHECKPOINT_NAME) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, **arrays)


def load(path: str | Path, template: AgentState) -> Checkpoint:
    """Reads a checkpoint; the agent state takes `template`'s tree structure, and each of its
    arrays must have the shape and dtype of the template's (the learner's layout changes
    between versions: 2026-12-23 replaced A^-1 by counts).

    Raises:
      OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError: the file is
        missing or unreadable, or holds another layout of the learner (ValueError).
    """
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        leaves = [jnp.asarray(data[f"agent_{i}"]) for i in range(meta["n_leaves"])]
        physics = np.array(data["physics"])
    expected = jax.tree.leaves(template)
    if len(leaves) != len(expected):
        raise ValueError(
            f"it holds {len(leaves)} arrays of the learner where this version of jaxcur keeps "
            f"{len(expected)} (a checkpoint of another version?)"
        )
    for i, (leaf, want) in enumerate(zip(leaves, expected, strict=True)):
        if leaf.shape != want.shape or leaf.dtype != want.dtype:
            raise ValueError(
                f"its learner array agent_{i} is {list(leaf.shape)} {leaf.dtype} where this "
                f"version of jaxcur keeps {list(want.shape)} {want.dtype} (a checkpoint of "
                "another version?)"
            )
    agent_state = jax.tree.unflatten(jax.tree.structure(template), leaves)
    model = WorldModel.from_dict(meta["model"])
    return Checkpoint(int(meta["step"]), agent_state, model, physics)
