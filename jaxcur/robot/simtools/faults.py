"""A config-driven fault injector for the stand-in (issue: robustness of the play loop).

Each interaction, with probability `rate`, one fault of the configured kinds is armed:

- `grasp_slip`: the next grasp closes on nothing (`slip_next`: the ideal arm welds nothing,
  an articulated arm's fingers close through the block);
- `block_knocked`: a random top block is knocked 3–5 cm aside onto the floor (held to the
  play area, and at least `KNOCK_MIN` from where it stood), as a careless elbow would,
  before the interaction's first snapshot;
- `perception_miss`: perception loses one random block in the next frame;
- `camera_fail`: the next snapshot raises `CameraError` (`SimCamera.fail_next`).

The loop never reads what was injected: it must detect each fault from what it sees.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from jaxcur.core.checks import fail, is_real
from jaxcur.robot.geometry import BLOCK_SIZE, PLAY_AREA, spaced

if TYPE_CHECKING:  # the config is read on every rig; the injector runs on the stand-in only
    from jaxcur.robot.backends.sim import Sim, SimArm, SimCamera
    from jaxcur.robot.backends.sim_articulated import ArticulatedSimArm

FAULT_KINDS = ("grasp_slip", "block_knocked", "perception_miss", "camera_fail")


KNOCK_MIN = 0.02  # m a knocked block moves at least, after the play area's edge holds it


@dataclasses.dataclass(frozen=True)
class FaultConfig:
    """Which faults to inject, and how often (per interaction)."""

    rate: float = 0.0
    kinds: tuple[str, ...] = FAULT_KINDS

    def __post_init__(self) -> None:
        if not is_real(self.rate) or not 0.0 <= self.rate <= 1.0:
            fail("faults.rate", self.rate, "expected a probability: a finite number in [0, 1]")
        if not isinstance(self.kinds, (list, tuple)) or not self.kinds:
            fail(
                "faults.kinds",
                self.kinds,
                f"expected a non-empty list drawn from {list(FAULT_KINDS)}",
            )
        for kind in self.kinds:
            if not isinstance(kind, str) or kind not in FAULT_KINDS:
                fail("faults.kinds", kind, f"expected each kind to be one of {list(FAULT_KINDS)}")
        if len(set(self.kinds)) != len(self.kinds):
            fail("faults.kinds", list(self.kinds), "expected each kind at most once")
        object.__setattr__(self, "kinds", tuple(self.kinds))  # a list given: frozen, hashable


class FaultInjector:
    """Arms the configured faults on the stand-in's camera, arm and world.

    A knocked block lands within `play_area` (|x|, |y| limits, metres; `PlayConfig.play_area`).
    """

    def __init__(
        self,
        config: FaultConfig,
        sim: Sim,
        camera: SimCamera,
        arm: SimArm | ArticulatedSimArm,
        *,
        play_area: tuple[float, float] = PLAY_AREA,
    ) -> None:
        self.config = config
        self.sim, self.camera, self.arm = sim, camera, arm
        self.play_area = play_area
        self.drop_next: str | None = None  # perception_miss: the colour lost next frame

    def inject(self, rng: np.random.Generator) -> dict | None:
        """Maybe arms one fault for this interaction; returns what was armed (for the log)."""
        if rng.uniform() >= self.config.rate:
            return None
        kind = str(rng.choice(self.config.kinds))
        if kind == "grasp_slip":
            self.arm.slip_next = True
            return {"kind": kind}
        if kind == "camera_fail":
            self.camera.fail_next = True
            return {"kind": kind}
        if kind == "perception_miss":
            self.drop_next = str(rng.choice(self.sim.colours))
            return {"kind": kind, "block": self.drop_next}
        return self._knock(rng)

    def _knock(self, rng: np.random.Generator) -> dict:
        tops = [c for c in self.sim.colours if self._is_top(c)]
        colour = str(rng.choice(tops))
        position = self.sim.block_pose(colour).position
        ax, ay = self.play_area
        for _ in range(50):
            angle = rng.uniform(0, 2 * math.pi)
            distance = rng.uniform(0.03, 0.05)  # then held to the play area
            x = float(np.clip(position[0] + distance * math.cos(angle), -ax, ax))
            y = float(np.clip(position[1] + distance * math.sin(angle), -ay, ay))
            moved = math.hypot(x - position[0], y - position[1])  # the edge may clip it
            if moved >= KNOCK_MIN and self._clear(colour, x, y):
                break
        else:
            return {"kind": "block_knocked", "block": colour, "skipped": True}
        self.sim.set_block(colour, x, y, BLOCK_SIZE / 2, rng.uniform(-0.4, 0.4))
        self.sim.settle()
        return {"kind": "block_knocked", "block": colour, "to": [round(x, 4), round(y, 4)]}

    def _is_top(self, colour: str) -> bool:
        pos = self.sim.block_pose(colour).position
        for other in self.sim.colours:
            p = self.sim.block_pose(other).position
            above = p[2] - pos[2] > BLOCK_SIZE / 2
            if other != colour and above and np.hypot(*(p[:2] - pos[:2])) < BLOCK_SIZE:
                return False
        return True

    def _clear(self, colour: str, x: float, y: float) -> bool:
        others = [self.sim.block_pose(c).position for c in self.sim.colours if c != colour]
        return spaced(x, y, others, 1.8)

    def filter(self, detections: Mapping) -> dict:
        """Applies an armed `perception_miss` to one frame's detections."""
        detections = dict(detections)
        if self.drop_next is not None:
            detections.pop(self.drop_next, None)
            self.drop_next = None
        return detections
