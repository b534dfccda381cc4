"""Memory: the robot's 3-D world model of its blocks (paper §III-A "Memory").

The overhead camera sees only the blocks on top. Memory keeps every block's position,
orientation, height and what lies beneath it, occluded blocks included, and after each
placement infers from the new detections whether the placed block stayed ("stable") or
ended lower than expected ("falling").

The update takes the previous model, the placed block's colour, where it was placed and the
new detections (paper §III-A). The rules, in order:

1. A block that is covered (another block was on it) and is not seen, or is seen only as a
   sliver inside its old footprint, has not moved.
2. A visible block whose detected centre, mapped at its believed height, lies within
   `moved_tol` of its believed position has not moved; its pose is refined from the image.
3. Every other visible block has moved. It rests on the highest free block beneath its
   detected centre (mapped at that block's top), else on the floor.
4. A block that is neither seen nor beneath a seen block is *missing*: perception lost it.
   Its belief is kept, and the caller decides (re-perceive, stop).

The outcome is "stable" when the placed block ends at the expected height, the target
stack's height plus one, within `place_tol` of the placement point; otherwise "falling".
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Protocol

import cv2
import numpy as np

from jaxcur.robot.geometry import BLOCK_SIZE, IMAGE_HW
from jaxcur.robot.pipeline.attention import Surface

SLIVER = 0.6  # a detection under this share of a whole face is a partly covered block
REST_TOL = 0.001  # metres: slack on "the centre lies over the lower block's face"


class DetectionLike(Protocol):
    """What memory reads of a perception `Detection` (read-only: it is frozen)."""

    @property
    def colour(self) -> str: ...

    @property
    def centroid(self) -> tuple[float, float]: ...

    @property
    def angle_deg(self) -> float: ...

    @property
    def area(self) -> int: ...


class CalibrationLike(Protocol):
    """What memory reads of a `Calibration`: pixel to table at a given height."""

    def pixel_to_table(self, uv: np.ndarray, z: float) -> np.ndarray: ...

    def table_to_pixel(self, xyz: np.ndarray) -> np.ndarray: ...

    def image_angle_to_yaw(self, uv: np.ndarray, angle_deg: float, z: float) -> float: ...


class WorldModelError(RuntimeError):
    """The detections cannot be reconciled with the world model."""


@dataclasses.dataclass(frozen=True)
class BlockBelief:
    """One block in the world model: centre (table metres), yaw, height, what is beneath."""

    colour: str
    x: float
    y: float
    yaw: float  # radians, modulo pi/2 (cubes)
    height: int  # 1 = on the floor
    below: str | None  # the block it rests on, None on the floor
    visible: bool  # seen from above in the last frame

    @property
    def top_z(self) -> float:
        """Height of the block's top face above the table, metres."""
        return self.height * BLOCK_SIZE


@dataclasses.dataclass(frozen=True)
class WorldModel:
    """The memory's world model: one belief per block, keyed by colour."""

    blocks: Mapping[str, BlockBelief]

    def covering(self, colour: str) -> str | None:
        """The block resting on `colour`, if any."""
        return next((b.colour for b in self.blocks.values() if b.below == colour), None)

    def stacks(self) -> list[list[str]]:
        """Every stack as its colours from bottom to top."""
        stacks = []
        for belief in self.blocks.values():
            if belief.below is None:
                stack = [belief.colour]
                while (above := self.covering(stack[-1])) is not None:
                    stack.append(above)
                stacks.append(stack)
        return stacks

    def tops(self) -> list[str]:
        """The colours on top of each stack."""
        return [stack[-1] for stack in self.stacks()]

    def stack_of(self, colour: str) -> list[str]:
        """The stack holding `colour`, bottom to top."""
        return next(s for s in self.stacks() if colour in s)

    def heights(self) -> dict[str, int]:
        """Each block's height, 1 = on the floor."""
        return {c: b.height for c, b in self.blocks.items()}

    def available_states(self, max_height: int) -> list[int]:
        """Heights one can place on: the floor and every stack lower than `max_height`."""
        heights = {len(s) for s in self.stacks() if len(s) < max_height}
        return sorted({0} | heights)

    def to_dict(self) -> dict:
        """A JSON-ready form (checkpoints)."""
        return {c: dataclasses.asdict(b) for c, b in self.blocks.items()}

    @classmethod
    def from_dict(cls, raw: Mapping[str, Mapping]) -> WorldModel:
        """Inverse of `to_dict`."""
        return cls({c: BlockBelief(**b) for c, b in raw.items()})


@dataclasses.dataclass(frozen=True)
class Target:
    """Where a block is put: the table point, the stack's height and its top block."""

    x: float
    y: float
    state: int  # height of the stack placed upon, 0 = the floor
    below: str | None  # the stack's top block, None on the floor


@dataclasses.dataclass(frozen=True)
class Inference:
    """The outcome inferred after a placement (paper §III-B step 10)."""

    stable: bool
    next_state: int  # the target stack's height after the placement, s' of Eq. (1)
    moved: tuple[str, ...]  # blocks found away from where memory had them
    missing: tuple[str, ...]  # blocks neither seen nor beneath a seen block


def _yaw(calibration: CalibrationLike, detection: DetectionLike, height: int) -> float:
    uv = np.asarray(detection.centroid, dtype=float)
    return float(calibration.image_angle_to_yaw(uv, detection.angle_deg, height * BLOCK_SIZE))


def _table_xy(calibration: CalibrationLike, detection: DetectionLike, height: int) -> np.ndarray:
    uv = np.asarray(detection.centroid, dtype=float)
    return np.asarray(calibration.pixel_to_table(uv, height * BLOCK_SIZE), dtype=float)


def initial_model(
    detections: Mapping[str, DetectionLike], calibration: CalibrationLike, colours: Sequence[str]
) -> WorldModel:
    """The starting world model: every block seen, standing alone on the floor (§IV-B)."""
    missing = [c for c in colours if c not in detections]
    if missing:
        raise WorldModelError(
            f"cannot start: blocks {missing} are not seen; every block must stand alone on "
            f"the floor in view at the start (seen: {sorted(detections)})"
        )
    blocks = {}
    for colour in colours:
        x, y = _table_xy(calibration, detections[colour], 1)
        yaw = _yaw(calibration, detections[colour], 1)
        blocks[colour] = BlockBelief(colour, float(x), float(y), yaw, 1, None, True)
    return WorldModel(blocks)


def update(
    model: WorldModel,
    placed: str,
    target: Target,
    detections: Mapping[str, DetectionLike],
    calibration: CalibrationLike,
    moved_tol: float = 0.006,
    place_tol: float = 0.009,
) -> tuple[WorldModel, Inference]:
    """The memory update after a placement (paper §III-A, §III-B steps 9–10)."""
    return _reconcile(model, placed, detections, calibration, moved_tol, target, place_tol)


def refresh(
    model: WorldModel,
    detections: Mapping[str, DetectionLike],
    calibration: CalibrationLike,
    moved_tol: float = 0.006,
) -> tuple[WorldModel, Inference]:
    """Reconciles the model with a new frame when nothing was placed (§III-B step 3)."""
    return _reconcile(model, None, detections, calibration, moved_tol, None, 0.0)


def _face_area(belief: BlockBelief, calibration: CalibrationLike) -> float:
    """Pixels a whole top face of this block covers, at its height."""
    half = BLOCK_SIZE / 2
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    centre = np.array([belief.x, belief.y])
    xyz = np.column_stack([corners + centre, np.full(4, belief.top_z)])
    u, v = np.asarray(calibration.table_to_pixel(xyz), dtype=float).T
    return 0.5 * abs(float(np.dot(u, np.roll(v, 1)) - np.dot(v, np.roll(u, 1))))


def _unmoved(
    belief: BlockBelief,
    covered: bool,
    detection: DetectionLike | None,
    calibration: CalibrationLike,
    moved_tol: float,
) -> bool:
    if detection is None:  # unseen: covered, or lost by perception (rule 4 decides)
        return True
    xy = _table_xy(calibration, detection, belief.height)
    distance = float(np.hypot(xy[0] - belief.x, xy[1] - belief.y))
    # a covered block shows at most a sliver of its face, anywhere inside its footprint; so
    # does one a falling block has just landed on
    loose = covered or detection.area < SLIVER * _face_area(belief, calibration)
    return distance <= (BLOCK_SIZE / 2 if loose else moved_tol)


def _reconcile(
    model: WorldModel,
    placed: str | None,
    detections: Mapping[str, DetectionLike],
    calibration: CalibrationLike,
    moved_tol: float,
    target: Target | None,
    place_tol: float,
) -> tuple[WorldModel, Inference]:
    unknown = sorted(set(detections) - set(model.blocks))
    if unknown:
        raise WorldModelError(
            f"detections of unknown blocks {unknown}; known: {sorted(model.blocks)}"
        )
    base = target.below if target is not None else None
    # rules 1-2: which blocks stayed put; a stack stays only up to its first moved block
    kept: dict[str, BlockBelief] = {}
    for stack in model.stacks():
        for level, colour in enumerate(stack):
            if colour == placed:
                break
            above = stack[level + 1] if level + 1 < len(stack) else None
            covered = (above is not None and above != placed) or colour == base
            belief = model.blocks[colour]
            if not _unmoved(belief, covered, detections.get(colour), calibration, moved_tol):
                break
            kept[colour] = belief
    # rule 3: moved blocks land on the highest free kept block beneath them, or the floor
    moved = [c for c in model.blocks if c not in kept]
    new = dict(kept)
    for colour in sorted((c for c in moved if c in detections), key=lambda c: c != placed):
        new[colour] = _landed(colour, detections[colour], new, calibration)
    # refine the pose of every uncovered block seen on top; mark what is seen
    supporting = {b.below for b in new.values()}
    for colour, belief in new.items():
        detection = detections.get(colour)
        if detection is not None and colour in kept and colour not in supporting:
            x, y = _table_xy(calibration, detection, belief.height)
            yaw = _yaw(calibration, detection, belief.height)
            belief = dataclasses.replace(belief, x=float(x), y=float(y), yaw=yaw)
        new[colour] = dataclasses.replace(belief, visible=detection is not None)
    # rule 4: a block neither seen nor covered is missing; its old belief is kept
    missing = [c for c in model.blocks if c not in detections and c not in supporting]
    for colour in missing:
        new[colour] = dataclasses.replace(model.blocks[colour], visible=False)
    result = WorldModel({c: new[c] for c in model.blocks})
    remaining = 0
    if base is not None:
        remaining = sum(1 for c in model.stack_of(base) if c in kept)
    return result, _infer(result, placed, target, place_tol, moved, tuple(missing), remaining)


def _landed(
    colour: str,
    detection: DetectionLike,
    beliefs: Mapping[str, BlockBelief],
    calibration: CalibrationLike,
) -> BlockBelief:
    """Rule 3: the block rests on the highest free block beneath its centre, else the floor.

    A cube resting on another has its centre over the other's face (else it tips), so
    "beneath" is: the centre lies inside the lower block's square (within `REST_TOL`).
    """
    covered = {b.below for b in beliefs.values()}
    candidates = sorted(
        (b for b in beliefs.values() if b.colour not in covered), key=lambda b: -b.height
    )
    for support in candidates:
        x, y = _table_xy(calibration, detection, support.height + 1)
        if _over_face(support, x, y):
            yaw = _yaw(calibration, detection, support.height + 1)
            return BlockBelief(
                colour, float(x), float(y), yaw, support.height + 1, support.colour, True
            )
    x, y = _table_xy(calibration, detection, 1)
    return BlockBelief(colour, float(x), float(y), _yaw(calibration, detection, 1), 1, None, True)


def _over_face(block: BlockBelief, x: float, y: float) -> bool:
    """Whether (x, y) lies over the block's top face (in the block's own frame)."""
    c, s = math.cos(block.yaw), math.sin(block.yaw)
    dx, dy = x - block.x, y - block.y
    along, across = c * dx + s * dy, -s * dx + c * dy
    return max(abs(along), abs(across)) < BLOCK_SIZE / 2 + REST_TOL


def _infer(
    model: WorldModel,
    placed: str | None,
    target: Target | None,
    place_tol: float,
    moved: Sequence[str],
    missing: tuple[str, ...],
    remaining: int,
) -> Inference:
    moved_others = tuple(c for c in moved if c != placed)
    if placed is None or target is None:
        return Inference(True, 0, moved_others, missing)
    belief = model.blocks[placed]
    at_point = math.hypot(belief.x - target.x, belief.y - target.y) <= place_tol
    stable = belief.height == target.state + 1 and belief.below == target.below and at_point
    # after a fall, s' is what is left of the target stack (k of SPEC §1), at least 1
    next_state = target.state + 1 if stable else max(1, remaining)
    return Inference(stable, next_state, moved_others, missing)


def rectangle(cx: float, cy: float, hx: float, hy: float, yaw: float) -> np.ndarray:
    """(4, 2) corners, in order, of the rectangle of half-sides (hx, hy) centred at (cx, cy)
    and turned by `yaw` (table metres)."""
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return local @ np.array([[c, s], [-s, c]]) + [cx, cy]


def block_footprint(block: BlockBelief) -> np.ndarray:
    """The block's square footprint on the table: (4, 2) corners in metres."""
    return rectangle(block.x, block.y, BLOCK_SIZE / 2, BLOCK_SIZE / 2, block.yaw)


def footprint(
    belief: BlockBelief, z: float, calibration: CalibrationLike, shape: tuple[int, int] = IMAGE_HW
) -> np.ndarray:
    """The block's square footprint, seen at height z, as a bool image mask."""
    xy = block_footprint(belief)
    uv = calibration.table_to_pixel(np.column_stack([xy, np.full(4, z)]))
    mask = np.zeros(shape, dtype=np.uint8)
    cv2.fillConvexPoly(mask, np.rint(uv).astype(np.int32), 1)
    return mask.astype(bool)


def surfaces(
    model: WorldModel, calibration: CalibrationLike, shape: tuple[int, int] = IMAGE_HW
) -> list[Surface]:
    """The stacks as attention sees them (paper §III-A "Attention", Fig. 3(d)).

    `top` is the top block's footprint at its top face; `support` is the intersection of the
    footprints of all the stack's blocks, each projected at the stack's top surface.
    """
    result = []
    for stack in model.stacks():
        z = len(stack) * BLOCK_SIZE
        prints = [footprint(model.blocks[c], z, calibration, shape) for c in stack]
        result.append(Surface(len(stack), prints[-1], np.logical_and.reduce(prints)))
    return result
