"""The play loop's checkpoint: learner, world model and physics in one `checkpoint.npz`.

Arrays and JSON text only, loaded without pickle: the agent state's leaves
(`agent_0`, `agent_1`, ...), the backend's physics state (`physics`, empty on real hardware)
and `meta` (the step, the world model, the number of leaves, and what the checkpoint belongs
to: the run's identity hash `run_id` and the digest of the log rows it was written after,
`log.digest`). The loop writes it atomically after each interaction's log row, so a resumed
run starts where it stopped, and only from the log it was written with.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcur.core.agent import AgentState
from jaxcur.io import store
from jaxcur.robot.pipeline.memory import WorldModel

CHECKPOINT_NAME = "checkpoint.npz"
GROWS_ON_RESUME = ("interactions",)  # the one key of a run's config a resume may change
NATURAL, OBJECT, TEXT = (int, "an integer >= 0"), (dict, "a JSON object"), (str, "a string")
META = {"step": NATURAL, "model": OBJECT, "n_leaves": NATURAL, "run": TEXT, "log": TEXT}


class CheckpointError(ValueError):
    """A checkpoint that cannot be read, or holds another layout; the message names it."""


@dataclasses.dataclass(frozen=True, eq=False)
class Checkpoint:
    """What a resumed run needs: the interactions done, the learner, memory, the physics,
    and what it belongs to."""

    step: int
    agent_state: AgentState
    model: WorldModel
    physics: np.ndarray  # the backend's `get_state()`; empty on real hardware
    run: str  # `run_id` of the run that wrote it
    log: str  # `log.digest` of the `step` log rows it was written after


def fixed_identity(ident: Mapping[str, Any]) -> dict:
    """A run's identity (`store.identity`) without the keys a resume may change
    (`GROWS_ON_RESUME`)."""
    config = {k: v for k, v in ident["config"].items() if k not in GROWS_ON_RESUME}
    return {"kind": ident.get("kind"), "stream": ident.get("stream"), "config": config}


def run_id(ident: Mapping[str, Any]) -> str:
    """The SHA-256 of a run's `fixed_identity`: the run a checkpoint belongs to."""
    return hashlib.sha256(json.dumps(fixed_identity(ident), sort_keys=True).encode()).hexdigest()


def save(writer: store.Run, checkpoint: Checkpoint) -> None:
    """Writes `checkpoint.npz` atomically through the run's writer."""
    leaves = jax.tree.leaves(checkpoint.agent_state)
    meta = {
        "step": checkpoint.step,
        "model": checkpoint.model.to_dict(),
        "n_leaves": len(leaves),
        "run": checkpoint.run,
        "log": checkpoint.log,
    }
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
      CheckpointError: naming `path`: it is missing, empty, truncated or not an archive of
        ours, lacks an array or a meta key, or holds another layout of the learner.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = _meta(str(data["meta"]))
            leaves = [jnp.asarray(data[f"agent_{i}"]) for i in range(meta["n_leaves"])]
            physics = np.array(data["physics"])
        model = WorldModel.from_dict(meta["model"])
    except CheckpointError as error:
        raise CheckpointError(f"{path} cannot be used: {error}") from None
    except (OSError, EOFError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as error:
        raise CheckpointError(f"{path} cannot be read ({type(error).__name__}: {error})") from None
    expected = jax.tree.leaves(template)
    if len(leaves) != len(expected):
        raise CheckpointError(
            f"{path} holds {len(leaves)} arrays of the learner where this version of jaxcur "
            f"keeps {len(expected)} (a checkpoint of another version?)"
        )
    for i, (leaf, want) in enumerate(zip(leaves, expected, strict=True)):
        if leaf.shape != want.shape or leaf.dtype != want.dtype:
            raise CheckpointError(
                f"{path}: its learner array agent_{i} is {list(leaf.shape)} {leaf.dtype} where "
                f"this version of jaxcur keeps {list(want.shape)} {want.dtype} (a checkpoint "
                "of another version?)"
            )
    agent_state = jax.tree.unflatten(jax.tree.structure(template), leaves)
    return Checkpoint(meta["step"], agent_state, model, physics, meta["run"], meta["log"])


def _meta(text: str) -> dict:
    """The checkpoint's meta JSON, each key of `META` present with its type."""
    try:
        meta = json.loads(text)
    except ValueError as error:
        raise CheckpointError(f"its meta is not JSON ({error})") from None
    if not isinstance(meta, dict):
        raise CheckpointError(f"its meta is {type(meta).__name__}, not a JSON object")
    for key, (kind, want) in META.items():
        if key not in meta:
            old = " (a jaxcur before 2026-12-23 did not record the run and log it belongs to)"
            raise CheckpointError(f"its meta has no {key!r}" + (old if kind is str else ""))
        value = meta[key]
        natural = isinstance(value, int) and not isinstance(value, bool) and value >= 0
        if not (natural if kind is int else isinstance(value, kind)):
            raise CheckpointError(f"its meta's {key!r} is {value!r}, expected {want}")
    return meta
