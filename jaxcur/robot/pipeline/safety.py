"""The safety monitor: the paper's teacher, in code (paper §IV-B, SPEC §4).

Before each pick and each place it checks, from the world model, that the move stays in the
arm's workspace and that the gripper's fingers clear the neighbouring blocks on the way
down. When they would not, it adjusts: first by turning the gripper 90° (a cube is grasped
by either pair of faces and placed the same modulo 90°), then, for a pick only, by nudging
the grasp point up to `nudge` metres away from the obstacle (the fingers centre the block
as they close), never out of the workspace. If no adjustment clears, it vetoes the move and
the loop asks the value system for its next choice. Every intervention is returned for the
log.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable

import numpy as np

from jaxcur.core.checks import fail, is_real
from jaxcur.robot.geometry import BLOCK_SIZE, FINGER, FINGER_X, FINGER_Z
from jaxcur.robot.pipeline.memory import BlockBelief, WorldModel, block_footprint, rectangle
from jaxcur.robot.pipeline.motor import MotorConfig, grasp_yaw, grasp_z, release_z
from jaxcur.robot.seams import Workspace


@dataclasses.dataclass(frozen=True)
class SafetyConfig:
    """Clearances of the monitor, metres."""

    margin: float = 0.002  # extra clearance around each finger
    nudge: float = 0.003  # how far a pick's grasp point may be moved off the block's centre

    def __post_init__(self) -> None:
        for key in ("margin", "nudge"):
            value = getattr(self, key)
            if not is_real(value) or not 0.0 <= value <= 0.01:
                fail(f"safety.{key}", value, "expected a finite number of metres in [0, 0.01]")


@dataclasses.dataclass(frozen=True)
class Verdict:
    """The monitor's answer for one move."""

    allowed: bool
    x: float
    y: float
    yaw: float
    interventions: tuple[dict, ...]


def overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two convex polygons (K x 2 corners, in order) intersect: separating axes."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for nx, ny in np.column_stack([-edges[:, 1], edges[:, 0]]):
            pa, pb = a @ (nx, ny), b @ (nx, ny)
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def fingers(x: float, y: float, yaw: float, margin: float) -> list[np.ndarray]:
    """The two fingers' footprints with the gripper at (x, y) and yaw."""
    c, s = math.cos(yaw), math.sin(yaw)
    return [
        rectangle(
            x + side * FINGER_X * c,
            y + side * FINGER_X * s,
            FINGER[0] + margin,
            FINGER[1] + margin,
            yaw,
        )
        for side in (-1.0, 1.0)
    ]


class SafetyMonitor:
    """Checks picks and places against the workspace and the neighbouring blocks.

    `clearance` (metres) is what the rig's arm needs around each finger beyond
    `config.margin`: 0 for fingers shaped as `geometry.FINGER` that go where they are sent
    (the stand-in's ideal gripper); an articulated arm's open fingers reach farther out and
    stray from their line while moving (`Rig.clearance`).
    """

    def __init__(
        self,
        workspace: Workspace,
        config: SafetyConfig | None = None,
        motor: MotorConfig | None = None,
        clearance: float = 0.0,
    ) -> None:
        self.workspace = workspace
        self.config = config or SafetyConfig()
        self.motor = motor or MotorConfig()
        self.clearance = clearance

    def _in_workspace(self, x: float, y: float, z: float) -> bool:
        return self.workspace.contains(x, y, self.motor.travel_height) and self.workspace.contains(
            x, y, z
        )

    def _clashes(self, x: float, y: float, yaw: float, bottom: float, obstacles) -> list[str]:
        hits = []
        for finger in fingers(x, y, yaw, self.config.margin + self.clearance):
            for block in obstacles:
                if block.top_z > bottom and overlap(finger, block_footprint(block)):
                    hits.append(block.colour)
        return sorted(set(hits))

    def check_pick(self, model: WorldModel, colour: str) -> Verdict:
        """The pick of `colour` (a top block): fingers down to its centre."""
        block = model.blocks[colour]
        z = grasp_z(block.top_z)
        bottom = z + FINGER_Z - FINGER[2]
        others = [b for c, b in model.blocks.items() if c != colour]
        log: list[dict] = []
        if not self._in_workspace(block.x, block.y, z):
            return Verdict(
                False,
                block.x,
                block.y,
                0.0,
                ({"kind": "veto_workspace", "move": "pick", "block": colour},),
            )
        base = grasp_yaw(block.yaw)
        for turn, yaw in enumerate((base, base + math.pi / 2)):
            hits = self._clashes(block.x, block.y, yaw, bottom, others)
            if not hits:
                return Verdict(True, block.x, block.y, yaw, tuple(log))
            log.append(
                {
                    "kind": "turn_gripper" if turn == 0 else "nudge",
                    "move": "pick",
                    "block": colour,
                    "obstacles": hits,
                }
            )
            for dx, dy in self._nudges(block, others, hits):
                x, y = block.x + dx, block.y + dy
                if self._in_workspace(x, y, z) and not self._clashes(x, y, yaw, bottom, others):
                    return Verdict(True, x, y, yaw, tuple(log))
        log.append({"kind": "veto_clearance", "move": "pick", "block": colour})
        return Verdict(False, block.x, block.y, base, tuple(log))

    def _nudges(self, block: BlockBelief, others, hits: Iterable[str]) -> list[tuple[float, float]]:
        """Small shifts of the grasp point away from the obstacles' centres."""
        near = [b for b in others if b.colour in hits]
        away = np.sum([[block.x - b.x, block.y - b.y] for b in near], axis=0)
        norm = float(np.hypot(*away))
        if norm == 0.0:
            return []
        unit = away / norm
        steps = (self.config.nudge / 2, self.config.nudge)
        return [(float(unit[0] * d), float(unit[1] * d)) for d in steps]

    def check_place(self, model: WorldModel, x: float, y: float, state: int, held: str) -> Verdict:
        """The place at (x, y) on a surface of height `state` (blocks): fingers and the held
        block down to the release height."""
        z = release_z(state * BLOCK_SIZE, self.motor)
        bottom = z + FINGER_Z - FINGER[2]
        others = [b for c, b in model.blocks.items() if c != held]
        if not self._in_workspace(x, y, z):
            return Verdict(False, x, y, 0.0, ({"kind": "veto_workspace", "move": "place"},))
        held_print = rectangle(x, y, BLOCK_SIZE / 2, BLOCK_SIZE / 2, self.motor.place_yaw)
        block_bottom = z - BLOCK_SIZE / 2
        blocked = sorted(
            b.colour
            for b in others
            if b.top_z > block_bottom + 1e-9 and overlap(held_print, block_footprint(b))
        )
        if blocked:
            return Verdict(
                False,
                x,
                y,
                0.0,
                ({"kind": "veto_clearance", "move": "place", "obstacles": blocked},),
            )
        log: list[dict] = []
        for turn, yaw in enumerate((self.motor.place_yaw, self.motor.place_yaw + math.pi / 2)):
            hits = self._clashes(x, y, yaw, bottom, others)
            if not hits:
                return Verdict(True, x, y, yaw, tuple(log))
            if turn == 0:
                log.append({"kind": "turn_gripper", "move": "place", "obstacles": hits})
        log.append({"kind": "veto_clearance", "move": "place", "obstacles": hits})
        return Verdict(False, x, y, self.motor.place_yaw, tuple(log))
