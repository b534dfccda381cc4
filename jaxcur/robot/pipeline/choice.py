"""Steps 4-6 of §III-B after the agent has acted: rank the pairs, find a placement for the
best one the scene admits (attention's biased search), pick a block for it, and have the
safety monitor check both moves."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from jaxcur.robot.geometry import BLOCK_SIZE
from jaxcur.robot.pipeline import attention, memory
from jaxcur.robot.pipeline.attention import Placement, Scene
from jaxcur.robot.pipeline.memory import CalibrationLike, Target, WorldModel
from jaxcur.robot.pipeline.safety import SafetyMonitor, Verdict


def rank_pairs(
    q: np.ndarray, available: np.ndarray, chosen: tuple[int, int], rng: np.random.Generator
) -> list[tuple[int, int]]:
    """The available pairs, the agent's choice first, then by Q (ties in random order)."""
    pairs = [(int(s), int(a)) for s, a in zip(*np.nonzero(available), strict=True)]
    jitter = rng.permutation(len(pairs))
    order = sorted(range(len(pairs)), key=lambda i: (-float(q[pairs[i]]), jitter[i]))
    ranked = [pairs[i] for i in order]
    ranked.remove(chosen)
    return [chosen, *ranked]


@dataclasses.dataclass(frozen=True, eq=False)
class Choice:
    """A move that passed the monitor: where, on what, which block, and the two verdicts
    (their x, y and yaw are the adjusted ones the arm is to use)."""

    placement: Placement  # its `rank` is its index in the ranking
    target: Target
    picked: str
    pick: Verdict
    place: Verdict


@dataclasses.dataclass(frozen=True)
class Chosen:
    """`choose`'s answer: the choice (None: no pair passed) and the jammed blocks.

    jammed: the blocks whose picks were vetoed for clearance when the agent's own pair
    (the ranking's first) had a placement but no block could be picked for it; when no pair
    passed at all, every block whose pick was vetoed; empty otherwise.
    """

    choice: Choice | None
    jammed: tuple[str, ...] = ()


def choose(
    model: WorldModel,
    ranked: list[tuple[int, int]],
    scene: Scene,
    calibration: CalibrationLike,
    safety: SafetyMonitor,
    rng: np.random.Generator,
    interventions: list[dict],
) -> Chosen:
    """Steps 5-6: the best-ranked pair the scene admits whose pick and place pass the
    safety monitor; its interventions are appended to `interventions`."""
    start = 0
    jammed: list[str] = []
    every: list[str] = []
    while start < len(ranked):
        found = scene.search(ranked[start:])
        if found is None:
            break
        placement = dataclasses.replace(found, rank=start + found.rank)
        start = placement.rank + 1
        choice, jam, vetoed = _try(model, placement, calibration, safety, rng, interventions)
        if choice is not None:
            return Chosen(choice, tuple(jammed))
        every.extend(vetoed)
        if placement.rank == 0:
            jammed = jam
    return Chosen(None, tuple(jammed or every))


def choose_floor(
    model: WorldModel,
    ranked: list[tuple[int, int]],
    scene: Scene,
    calibration: CalibrationLike,
    safety: SafetyMonitor,
    rng: np.random.Generator,
    interventions: list[dict],
    tries: int = 40,
    spacing: float = 10.0,
) -> Choice | None:
    """The last resort when `choose` found nothing: the floor pair (0, 0) at free-floor
    points farther from the centre than the one `search` offers (up to `tries` of them,
    `spacing` px apart, nearest first). A free point next to a tower can be vetoed for the
    fingers' clearance while free floor farther out is not."""
    if (0, 0) not in ranked:
        return None
    rank = ranked.index((0, 0))
    bits = np.zeros(len(attention.BIT_OFFSETS), dtype=bool)
    for point in scene.free_points(tries, spacing):
        placement = Placement(point, 0, 0, bits.copy(), rank)
        choice, *_ = _try(model, placement, calibration, safety, rng, interventions)
        if choice is not None:
            return choice
    return None


def _try(
    model: WorldModel,
    placement: Placement,
    calibration: CalibrationLike,
    safety: SafetyMonitor,
    rng: np.random.Generator,
    interventions: list[dict],
) -> tuple[Choice | None, list[str], list[str]]:
    """The placement with the first pick candidate whose pick and place pass the monitor;
    else None, the jammed blocks (those whose picks were vetoed, none when the place was
    vetoed: it is vetoed whichever block is carried) and every block whose pick was vetoed."""
    s = placement.state
    x, y = calibration.pixel_to_table(np.asarray(placement.point, dtype=float), s * BLOCK_SIZE)
    below = stack_under(model, calibration, placement.point, s)
    target = Target(float(x), float(y), s, below)
    vetoed = []
    for picked in pick_candidates(model, calibration, placement, below, rng):
        pick = safety.check_pick(model, picked)
        interventions.extend(pick.interventions)
        if not pick.allowed:
            vetoed.append(picked)
            continue
        place = safety.check_place(model, target.x, target.y, s, picked)
        interventions.extend(place.interventions)
        if place.allowed:
            return Choice(placement, target, picked, pick, place), vetoed, vetoed
        return None, [], vetoed
    return None, vetoed, vetoed


def pick_candidates(
    model: WorldModel,
    calibration: CalibrationLike,
    placement: Placement,
    below: str | None,
    rng: np.random.Generator,
) -> list[str]:
    """Step 6: top blocks outside the placement's field and not of the target stack,
    shuffled by `rng` (moving one inside the field would change (s, a))."""
    target_stack = model.stack_of(below) if below is not None else []
    u, v = placement.point
    half = attention.FIELD // 2 + attention.SHIFT
    candidates = []
    for colour in model.tops():
        if colour in target_stack:
            continue
        block = model.blocks[colour]
        mask = memory.footprint(block, block.top_z, calibration)
        if mask[max(v - half, 0) : v + half, max(u - half, 0) : u + half].any():
            continue
        candidates.append(colour)
    return [candidates[i] for i in rng.permutation(len(candidates))]


def stack_under(
    model: WorldModel, calibration: CalibrationLike, point: tuple[int, int], state: int
) -> str | None:
    """The top block of the height-`state` stack nearest the placement point."""
    if state == 0:
        return None
    u, v = point
    best, best_d = None, math.inf
    for stack in model.stacks():
        if len(stack) != state:
            continue
        top = model.blocks[stack[-1]]
        pu, pv = calibration.table_to_pixel(np.array([top.x, top.y, top.top_z]))
        d = math.hypot(pu - u, pv - v)
        if d < best_d:
            best, best_d = stack[-1], d
    return best
