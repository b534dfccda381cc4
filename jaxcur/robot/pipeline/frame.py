"""The per-frame host pipeline (paper §III-A, §III-B steps 2-3 and 5): the functions the
play loop calls on every frame, and the ones `perception_eval` times.

`perceive` finds the blocks in a frame (step 2); `look` also reconciles memory's world
model with them when nothing was placed (step 3); `attend` builds attention's maps of the
model's scene, which give the admitted (state, action) pairs and the biased search (step 5).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping

import numpy as np

from jaxcur.robot.pipeline import attention, memory
from jaxcur.robot.pipeline.memory import CalibrationLike, Inference, WorldModel
from jaxcur.robot.pipeline.perception import Detection, PerceptionConfig, detect

Lose = Callable[[Mapping[str, Detection]], dict[str, Detection]]  # drops detections (faults)


def perceive(
    image: np.ndarray, config: PerceptionConfig, lose: Lose | None = None
) -> dict[str, Detection]:
    """Step 2: the visible blocks of the frame by colour (`perception.detect`); `lose`, the
    stand-in's fault injector, may drop some."""
    detections = detect(image, config)
    return lose(detections) if lose is not None else detections


@dataclasses.dataclass(frozen=True, eq=False)
class Look:
    """One frame seen with memory: the detections, the reconciled model and what changed."""

    detections: dict[str, Detection]
    model: WorldModel
    inference: Inference  # `moved` and `missing` blocks (nothing was placed)


def look(
    image: np.ndarray,
    model: WorldModel,
    calibration: CalibrationLike,
    config: PerceptionConfig,
    lose: Lose | None = None,
) -> Look:
    """Steps 2-3 before acting: perception, then memory's update without a placement."""
    detections = perceive(image, config, lose)
    new, inference = memory.refresh(model, detections, calibration)
    return Look(detections, new, inference)


@dataclasses.dataclass(frozen=True, eq=False)
class Attended:
    """Attention's view of a world model: its stacks as surfaces, and the scene's maps."""

    surfaces: list[attention.Surface]
    scene: attention.Scene


def attend(
    model: WorldModel, calibration: CalibrationLike, floor_mask: np.ndarray | None = None
) -> Attended:
    """The scene attention searches (§III-A): `memory.surfaces` and an `attention.Scene`,
    whose floor placements are centred inside `floor_mask` (None: anywhere)."""
    surfaces = memory.surfaces(model, calibration)
    return Attended(surfaces, attention.Scene(surfaces, floor_mask))
