"""Random block arrangements on the stand-in, and their ground truth (tests, evaluation).

`random_scene` puts every block of the sim into a random arrangement of the kinds the robot
meets in play (paper §III-B): blocks lying on the table at random yaws, blocks set side by
side (touching, gap 0-0.5 mm, the same yaw) and stacks of up to three blocks with small
offsets (at most 6 mm from the block beneath, so every stack stands). Groups are kept apart
so that no stack leans over another group in the image (a 3-stack's top is seen up to
~12 mm outwards of its base near the frame's edge), and inside the camera's view.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from jaxcur.core.constants import N_ACTIONS
from jaxcur.robot.backends.sim import BlockPose, Sim
from jaxcur.robot.geometry import BLOCK_SIZE, MAX_HEIGHT
from jaxcur.robot.pipeline.memory import BlockBelief, WorldModel

HALF_X, HALF_Y = 0.18, 0.14  # metres: every block centre stays inside |x|, |y| <= these
MAX_OFFSET = 0.006  # metres, a stacked block's centre from the centre of the one beneath
MAX_GAP = 0.0005  # metres between touching blocks
STACK_YAW_JITTER = math.radians(2.0)  # a stacked block's yaw relative to the one beneath
CLEARANCE = 0.02  # metres between the bounding circles of separate groups
_HALF_DIAGONAL = BLOCK_SIZE / math.sqrt(2)


@dataclasses.dataclass(frozen=True)
class Layout:
    """Which block is on which: `stacks` lists every block once, bottom -> top (a block on
    its own is a stack of one); `touching` lists groups of table-level blocks set side by
    side."""

    stacks: tuple[tuple[str, ...], ...]
    touching: tuple[tuple[str, ...], ...] = ()

    def level(self, colour: str) -> int:
        """0 for a block on the table, 1 for one on a block, ..."""
        for stack in self.stacks:
            if colour in stack:
                return stack.index(colour)
        raise KeyError(f"colour {colour!r} is not in the layout")

    def top_height(self, colour: str) -> float:
        """The nominal height of the block's top face, metres."""
        return (self.level(colour) + 1) * BLOCK_SIZE

    def below(self, colour: str) -> tuple[str, ...]:
        """The blocks underneath, bottom first."""
        for stack in self.stacks:
            if colour in stack:
                return stack[: stack.index(colour)]
        raise KeyError(f"colour {colour!r} is not in the layout")

    @property
    def tops(self) -> tuple[str, ...]:
        """The block at the top of each stack: those with nothing on them."""
        return tuple(stack[-1] for stack in self.stacks)


_PARTITIONS = ((1, 1, 1, 1), (2, 1, 1), (2, 2), (3, 1), (2, 1), (3,), (1, 1, 1), (2,), (1, 1))


def _partition(n: int, rng: np.random.Generator) -> list[int]:
    options = [p for p in _PARTITIONS if sum(p) == n]
    if not options:  # not 2, 3 or 4 blocks: groups of at most three
        sizes, left = [], n
        while left:
            sizes.append(int(rng.integers(1, min(3, left) + 1)))
            left -= sizes[-1]
        return sizes
    return list(options[int(rng.integers(len(options)))])


def _group_offsets(
    kind: str, size: int, yaw: float, rng: np.random.Generator
) -> list[tuple[float, float, int, float]]:
    """Block (dx, dy, level, yaw) of a group relative to its centre."""
    if kind == "stack":
        out, x, y, z_yaw = [], 0.0, 0.0, yaw
        for level in range(size):
            if level:
                r = MAX_OFFSET * math.sqrt(rng.uniform())
                t = rng.uniform(0, 2 * math.pi)
                x, y = x + r * math.cos(t), y + r * math.sin(t)
                z_yaw += rng.uniform(-STACK_YAW_JITTER, STACK_YAW_JITTER)
            out.append((x, y, level, z_yaw))
        return out
    # touching: a row, or for three blocks sometimes an L; cells in the block's frame
    grid = [(0, 0), (1, 0), (2, 0)][:size]
    if size == 3 and rng.uniform() < 0.5:
        grid = [(0, 0), (1, 0), (1, 1)]
    cells = [(float(cx), float(cy)) for cx, cy in grid]
    steps = BLOCK_SIZE + rng.uniform(0.0, MAX_GAP, size=2)  # the gaps along the two axes
    pts = np.array([(cx * steps[0], cy * steps[1]) for cx, cy in cells])
    pts -= pts.mean(axis=0)
    c, s = math.cos(yaw), math.sin(yaw)
    return [(c * px - s * py, s * px + c * py, 0, yaw) for px, py in pts]


def random_scene(sim: Sim, rng: np.random.Generator, max_tries: int = 50) -> Layout:
    """Puts all of `sim`'s blocks into a random arrangement and lets it settle.

    Draws a partition of the blocks into groups; each group of two or more is a stack
    (up to three high) or a touching row; groups are placed apart at random inside the
    view. Retries (up to `max_tries`) if anything moved while settling.
    """
    colours = list(sim.colours)
    sim.release()
    sim.hide_board()
    for _ in range(max_tries):
        order = [colours[i] for i in rng.permutation(len(colours))]
        sizes = _partition(len(order), rng)
        groups, start = [], 0
        for size in sizes:
            members = order[start : start + size]
            start += size
            kind = "single" if size == 1 else ("stack" if rng.uniform() < 0.5 else "touch")
            yaw = float(rng.uniform(-math.pi, math.pi))
            offsets = _group_offsets(kind, size, yaw, rng)
            radius = max(math.hypot(dx, dy) for dx, dy, _, _ in offsets) + _HALF_DIAGONAL
            groups.append((kind, members, offsets, radius))
        centres = _place(groups, rng)
        if centres is None:
            continue
        targets = {}
        for (_kind, members, offsets, _r), (cx, cy) in zip(groups, centres, strict=True):
            for colour, (dx, dy, level, yaw) in zip(members, offsets, strict=True):
                z = BLOCK_SIZE / 2 + level * BLOCK_SIZE
                targets[colour] = (cx + dx, cy + dy, z)
                sim.set_block(colour, cx + dx, cy + dy, z, yaw)
        sim.settle()
        if all(_at_rest(sim, colour, target) for colour, target in targets.items()):
            stacks: list[tuple[str, ...]] = []
            for kind, members, _, _ in groups:
                if kind == "stack":
                    stacks.append(tuple(members))
                else:
                    stacks.extend((colour,) for colour in members)
            touching = tuple(tuple(m) for k, m, _, _ in groups if k == "touch")
            return Layout(stacks=tuple(stacks), touching=touching)
    raise RuntimeError(f"random_scene: no arrangement came to rest in {max_tries} tries")


def _place(groups: list, rng: np.random.Generator, tries: int = 500) -> list | None:
    """Group centres inside the view, every pair of bounding circles `CLEARANCE` apart."""
    centres: list[tuple[float, float]] = []
    for _kind, _members, _offsets, radius in groups:
        reach = radius - _HALF_DIAGONAL  # how far the member centres stray from the centre
        for _ in range(tries):
            x = rng.uniform(-HALF_X + reach, HALF_X - reach)
            y = rng.uniform(-HALF_Y + reach, HALF_Y - reach)
            if all(
                math.hypot(x - px, y - py) >= radius + other[3] + CLEARANCE
                for (px, py), other in zip(centres, groups, strict=False)
            ):
                centres.append((x, y))
                break
        else:
            return None
    return centres


def _at_rest(sim: Sim, colour: str, target: tuple[float, float, float]) -> bool:
    pose = sim.block_pose(colour)
    moved = float(np.linalg.norm(pose.position - np.asarray(target)))
    return pose.upright and moved < 0.002


def visible_truth(sim: Sim, min_pixels: int = 1) -> dict[str, tuple[tuple[float, float], int]]:
    """Ground truth from the sim's segmentation: colour -> ((u, v) centroid of the block's
    visible top-face pixels, their number), for blocks showing at least `min_pixels`."""
    seg = sim.segmentation()
    truth = {}
    for i, colour in enumerate(sim.colours):
        rows, cols = np.nonzero(seg == i)
        if len(rows) >= max(1, min_pixels):
            truth[colour] = ((float(cols.mean()), float(rows.mean())), len(rows))
    return truth


def true_angle_deg(yaw: float) -> float:
    """A block's yaw (radians) as perception's on-screen angle in [0, 90): the stand-in's
    camera has +u along table +x and -v along table +y, so it is the yaw modulo 90°."""
    return math.degrees(yaw) % 90.0


def angle_error_deg(a: float, b: float) -> float:
    """|a - b| for angles modulo 90°, in [0, 45]."""
    return abs((a - b + 45.0) % 90.0 - 45.0)


VISIBLE_PIXELS = 200  # a top face showing this many pixels is "visible": a third of a face


@dataclasses.dataclass(frozen=True)
class FrameScore:
    """Detections of one frame against the truth (`score`).

    visible: colours whose top face shows at least `visible_pixels`: each must be detected.
    missed: visible colours not detected. false: colours detected whose top face shows fewer
    than `visible_pixels / 2` (a slack band in between, where a sliver of a face peeks out
    from under a block, may go either way). centroid_px and angle_deg: per detected
    visible colour, the distance of the centroid from the truth's and the orientation error
    modulo 90°.
    """

    visible: tuple[str, ...]
    missed: tuple[str, ...]
    false: tuple[str, ...]
    centroid_px: dict[str, float]
    angle_deg: dict[str, float]


def score(
    detections: dict,
    truth: dict[str, tuple[tuple[float, float], int]],
    yaws: dict[str, float],
    visible_pixels: int = VISIBLE_PIXELS,
) -> FrameScore:
    """Scores `perception.detect`'s output against `visible_truth(sim, 1)` and the blocks'
    true yaws (radians). The orientation's truth is the true yaw as a screen angle
    (`true_angle_deg`), not the segmentation's shape: it is what the arm needs."""
    visible = tuple(c for c, (_, n) in truth.items() if n >= visible_pixels)
    missed = tuple(c for c in visible if c not in detections)
    false = tuple(c for c in detections if truth.get(c, ((0.0, 0.0), 0))[1] < visible_pixels / 2)
    centroid, angle = {}, {}
    for c in visible:
        if c in detections:
            d = detections[c]
            centroid[c] = float(np.hypot(*np.subtract(d.centroid, truth[c][0])))
            angle[c] = angle_error_deg(d.angle_deg, true_angle_deg(yaws[c]))
    return FrameScore(visible, missed, false, centroid, angle)


def layout_model(layout: Layout, poses: Mapping[str, BlockPose]) -> WorldModel:
    """Memory's model of a random scene as play would have built it: each block where it
    was last seen (here, its true pose), stacked as the layout says."""
    blocks = {}
    for stack in layout.stacks:
        for level, colour in enumerate(stack):
            x, y = (float(v) for v in poses[colour].position[:2])
            below = stack[level - 1] if level else None
            yaw = poses[colour].yaw % (math.pi / 2)
            blocks[colour] = BlockBelief(
                colour, x, y, yaw, level + 1, below, level == len(stack) - 1
            )
    return WorldModel(blocks)


def random_ranking(model: WorldModel, rng: np.random.Generator) -> list[tuple[int, int]]:
    """Every (state, action) of the model's available states, in random order."""
    pairs = [(s, a) for s in model.available_states(MAX_HEIGHT) for a in range(N_ACTIONS)]
    return [pairs[i] for i in rng.permutation(len(pairs))]
