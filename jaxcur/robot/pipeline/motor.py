"""Motor: pick and place from calibrated positions and memory heights (paper §III-A "Motor").

The primitives of §III-B step 7 (reach, grasp, move up, move down, release, move out of
view) composed into a pick and a place. Positions come from the calibrated camera and the
world model; the place is gentle, releasing the block `release_gap` above the highest
surface at the point, with a fixed orientation (the paper fixed it too), then the arm moves
out of the camera's view.
"""

from __future__ import annotations

import dataclasses
import math

from jaxcur.core.checks import fail, is_real
from jaxcur.robot.geometry import BLOCK_SIZE, MAX_HEIGHT
from jaxcur.robot.seams import Arm


@dataclasses.dataclass(frozen=True)
class MotorConfig:
    """Heights of the pick-and-place moves, in table metres."""

    travel_height: float = 0.12  # gripper height for moves between pick and place
    release_gap: float = 0.001  # the block's bottom this far above the surface at release
    place_yaw: float = 0.0  # the fixed orientation blocks are placed with, radians

    def __post_init__(self) -> None:
        low = BLOCK_SIZE * (MAX_HEIGHT + 1)  # above the highest tower, carrying a block
        if not is_real(self.travel_height) or not low <= self.travel_height <= 0.3:
            fail(
                "motor.travel_height",
                self.travel_height,
                f"expected a finite number of metres in [{low:g}, 0.3] (above a 3-stack "
                "carrying a block)",
            )
        if not is_real(self.release_gap) or not 0.0 <= self.release_gap <= 0.01:
            fail(
                "motor.release_gap",
                self.release_gap,
                "expected a finite number of metres in [0, 0.01]",
            )
        if not is_real(self.place_yaw) or not -math.pi <= self.place_yaw <= math.pi:
            fail(
                "motor.place_yaw",
                self.place_yaw,
                "expected a finite number of radians in [-pi, pi]",
            )


def grasp_yaw(block_yaw: float) -> float:
    """The gripper yaw closest to 0 that lines the fingers up with the cube's faces."""
    quarter = math.pi / 2
    return (block_yaw + quarter / 2) % quarter - quarter / 2


def grasp_z(top_z: float) -> float:
    """The gripper height that grasps a block whose top face is at `top_z`: its centre."""
    return top_z - BLOCK_SIZE / 2


def release_z(surface_z: float, config: MotorConfig) -> float:
    """The gripper height that releases a block `config.release_gap` above `surface_z`."""
    return surface_z + BLOCK_SIZE / 2 + config.release_gap


def pick(
    arm: Arm, x: float, y: float, top_z: float, yaw: float, config: MotorConfig = MotorConfig()
) -> bool:
    """Reach above the block whose top face is at `top_z`, move down to its centre, grasp,
    move up; returns whether the block is held."""
    arm.reach(x, y, config.travel_height, yaw)
    arm.move_down(grasp_z(top_z))
    held = arm.grasp()
    if not held:
        arm.release()
    arm.move_up(config.travel_height)
    return held


def place(
    arm: Arm,
    x: float,
    y: float,
    surface_z: float,
    yaw: float,
    config: MotorConfig = MotorConfig(),
) -> None:
    """Reach above (x, y), lower the block gently onto the surface at `surface_z`, release,
    and move out of the camera's view."""
    arm.reach(x, y, config.travel_height, yaw)
    arm.move_down(release_z(surface_z, config))
    arm.release()
    arm.move_up(config.travel_height)
    arm.move_out_of_view()
