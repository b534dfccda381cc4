"""The robot's geometry: the one home of every size the pipeline and the backends share.

Table metres (x, y on the table, z up from its surface, `jaxcur.robot.seams`) and image
pixels. Nothing here imports a backend, so the real Katana's path loads it without MuJoCo.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence

import numpy as np

BLOCK_SIZE = 0.025  # metres, the paper's wooden cubes (§IV-B)
COLOURS = ("red", "green", "blue", "yellow")  # the four blocks, in the stand-in's order
MAX_HEIGHT = 3  # towers stop at this height (§IV-B), so it is never offered to place on
PLAY_AREA = (0.14, 0.1)  # metres, the |x|, |y| limits of floor placements (the play area)


@dataclasses.dataclass(frozen=True)
class BasePose:
    """Where an arm's base frame sits on the table: its origin in table metres, its yaw in
    radians.

    `yaw` is the angle of the arm's x-axis from the table's x-axis, counter-clockwise seen
    from above; `z` is the height of the base frame's origin above the table surface (each
    arm's backend says where its origin is).
    """

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0


def to_base(
    x: float, y: float, z: float, yaw: float, base: BasePose
) -> tuple[float, float, float, float]:
    """A table pose (metres, the gripper's yaw) in the frame of an arm's base at `base`:
    rotated by -base.yaw about its origin; the yaw is `yaw - base.yaw`, not wrapped."""
    dx, dy = x - base.x, y - base.y
    c, s = math.cos(base.yaw), math.sin(base.yaw)
    return c * dx + s * dy, -s * dx + c * dy, z - base.z, yaw - base.yaw


IMAGE_SHAPE = (480, 640, 3)  # the overhead camera's RGB frame, uint8: (rows, columns, 3)
IMAGE_HW = IMAGE_SHAPE[:2]  # (rows, columns)
IMAGE_SIZE = (IMAGE_SHAPE[1], IMAGE_SHAPE[0])  # (width, height), as OpenCV asks for it

# The fingers, in the gripper frame (its origin at the held block's centre): half-sizes,
# their centres' offset along the gripper's x axis, and their height above the origin.
FINGER = (0.003, 0.012, 0.012)
FINGER_X = BLOCK_SIZE / 2 + 0.004
FINGER_Z = 0.008  # bottom 4 mm below the block's centre, 8.5 mm above its bottom face

# The calibration checkerboard (printed for the real rig, modelled in the stand-in).
BOARD_SQUARE = 0.02  # metres, the squares' side
BOARD_SQUARES = (8, 6)  # squares along x and y
BOARD_PATTERN = (BOARD_SQUARES[0] - 1, BOARD_SQUARES[1] - 1)  # inner corners: 7 x 5
BOARD_TOP = 0.0014  # metres, the squares' top face above the board's origin
# where the stand-in lays the board to calibrate its camera (its centre, table metres)
BOARD_POSITIONS = ((0.0, 0.0), (-0.08, -0.06), (0.08, -0.06), (-0.08, 0.06), (0.08, 0.06))


def board_corners(x: float, y: float, z: float) -> np.ndarray:
    """The checkerboard's inner corners in table metres, row-major from -x,-y: (35, 3), for
    the board's origin at (x, y, z)."""
    nx, ny = BOARD_SQUARES
    cx = (np.arange(1, nx) - nx / 2) * BOARD_SQUARE + x
    cy = (np.arange(1, ny) - ny / 2) * BOARD_SQUARE + y
    gx, gy = np.meshgrid(cx, cy)
    surface = z + BOARD_TOP
    return np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, surface)], axis=1)


def spaced(
    x: float, y: float, others: Iterable[Sequence[float] | np.ndarray], blocks: float
) -> bool:
    """Whether (x, y) lies more than `blocks` block sizes from each point of `others` (x, y
    first), measured on the table."""
    return all(np.hypot(p[0] - x, p[1] - y) > blocks * BLOCK_SIZE for p in others)
