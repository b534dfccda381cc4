"""Memory's world model on constructed detections (the sim-driven sequence is in
test_memory_sim.py): heights of occluded blocks, moves, topples, and the inferred outcome."""

import dataclasses

import numpy as np
import pytest

from jaxcur.robot.geometry import BLOCK_SIZE
from jaxcur.robot.pipeline.memory import (
    Target,
    WorldModel,
    WorldModelError,
    initial_model,
    refresh,
    surfaces,
    update,
)

CAMERA_Z, FOCAL = 1.2, 1000.0  # a pinhole 1.2 m up, 1000 px per metre at the table


class Pinhole:
    """A calibration for a camera looking straight down: exact pixel <-> table maps."""

    def pixel_to_table(self, uv, z):
        uv = np.asarray(uv, dtype=float)
        scale = (CAMERA_Z - z) / CAMERA_Z / FOCAL
        return np.stack([(uv[..., 0] - 320) * scale, (240 - uv[..., 1]) * scale], axis=-1)

    def image_angle_to_yaw(self, uv, angle_deg, z):
        return np.radians(-angle_deg) % (np.pi / 2)  # image v points opposite to table y

    def table_to_pixel(self, xyz):
        xyz = np.asarray(xyz, dtype=float)
        scale = FOCAL * CAMERA_Z / (CAMERA_Z - xyz[..., 2])
        return np.stack([320 + xyz[..., 0] * scale, 240 - xyz[..., 1] * scale], axis=-1)


@dataclasses.dataclass(frozen=True)
class Seen:
    colour: str
    centroid: tuple
    angle_deg: float = 0.0
    area: int = 676  # a whole 25 mm face, 26 px a side


CAL = Pinhole()
COLOURS = ("red", "green", "blue", "yellow")
START = {"red": (-0.1, 0.0), "green": (-0.03, 0.0), "blue": (0.04, 0.0), "yellow": (0.11, 0.0)}


def seen(colour, x, y, height, angle=0.0, area=676):
    """The detection of a block whose top face is centred at (x, y) at `height`."""
    u, v = CAL.table_to_pixel(np.array([x, y, height * BLOCK_SIZE]))
    return Seen(colour, (float(u), float(v)), angle, area)


def start_model():
    return initial_model({c: seen(c, *START[c], 1) for c in COLOURS}, CAL, COLOURS)


def test_initial_model_puts_every_block_on_the_floor():
    model = start_model()
    assert model.heights() == dict.fromkeys(COLOURS, 1)
    for colour, (x, y) in START.items():
        assert model.blocks[colour].x == pytest.approx(x, abs=1e-9)
        assert model.blocks[colour].y == pytest.approx(y, abs=1e-9)
    assert model.available_states(3) == [0, 1]


def test_initial_model_needs_every_block():
    with pytest.raises(WorldModelError, match="'yellow'"):
        initial_model({c: seen(c, *START[c], 1) for c in COLOURS[:3]}, CAL, COLOURS)


def _stack_three():
    """red on blue, then green on red: a 3-stack over blue's spot."""
    model = start_model()
    bx, by = START["blue"]
    frame = {"red": seen("red", bx, by, 2), "green": seen("green", *START["green"], 1)}
    frame["yellow"] = seen("yellow", *START["yellow"], 1)
    model, first = update(model, "red", Target(bx, by, 1, "blue"), frame, CAL)
    frame = {"green": seen("green", bx, by + 0.002, 3), "yellow": frame["yellow"]}
    model, second = update(model, "green", Target(bx, by, 2, "red"), frame, CAL)
    return model, first, second


def test_stacking_keeps_occluded_heights():
    model, first, second = _stack_three()
    assert first.stable and first.next_state == 2
    assert second.stable and second.next_state == 3
    assert model.heights() == {"red": 2, "green": 3, "blue": 1, "yellow": 1}
    assert model.blocks["green"].below == "red" and model.blocks["red"].below == "blue"
    assert not model.blocks["red"].visible and not model.blocks["blue"].visible
    assert model.stacks() == [["blue", "red", "green"], ["yellow"]]
    assert model.available_states(3) == [0, 1]


def test_a_topple_is_falling_and_what_remains_sets_the_next_state():
    model, _, _ = _stack_three()
    bx, by = START["blue"]
    # yellow placed on the 3-stack falls, knocking green off; red stays on blue
    frame = {
        "yellow": seen("yellow", bx + 0.04, by, 1),
        "green": seen("green", bx, by - 0.045, 1, angle=20.0),
        "red": seen("red", bx, by, 2),
    }
    model, outcome = update(model, "yellow", Target(bx, by, 3, "green"), frame, CAL)
    assert not outcome.stable and outcome.next_state == 2
    assert outcome.moved == ("green",)
    assert model.heights() == {"red": 2, "green": 1, "blue": 1, "yellow": 1}
    assert model.blocks["green"].below is None and model.blocks["red"].visible


def test_a_sliver_of_the_block_beneath_does_not_move_it():
    model = start_model()
    bx, by = START["blue"]
    # red placed 8 mm off-centre stays; a 8 mm strip of blue shows beside it
    frame = {c: seen(c, *START[c], 1) for c in ("green", "yellow")}
    frame["red"] = seen("red", bx + 0.008, by, 2)
    frame["blue"] = seen("blue", bx - 0.0085, by, 1)
    model, outcome = update(model, "red", Target(bx + 0.008, by, 1, "blue"), frame, CAL)
    assert outcome.stable and outcome.moved == ()
    assert model.blocks["blue"].x == pytest.approx(bx, abs=1e-9)
    assert model.blocks["red"].height == 2


def test_a_block_landing_off_the_point_is_falling():
    model = start_model()
    bx, by = START["blue"]
    frame = {c: seen(c, *START[c], 1) for c in ("green", "yellow", "blue")}
    frame["red"] = seen("red", bx + 0.03, by, 1)
    model, outcome = update(model, "red", Target(bx + 0.014, by, 1, "blue"), frame, CAL)
    assert not outcome.stable and outcome.next_state == 1
    assert model.heights() == dict.fromkeys(COLOURS, 1)


def test_a_falling_block_can_land_on_a_neighbour():
    model = start_model()
    gx, gy = START["green"]
    frame = {c: seen(c, *START[c], 1) for c in ("blue", "yellow")}
    frame["red"] = seen("red", gx + 0.003, gy, 2)  # green is hidden under red now
    model, outcome = update(model, "red", Target(*START["blue"], 1, "blue"), frame, CAL)
    assert not outcome.stable
    assert model.blocks["red"].height == 2 and model.blocks["red"].below == "green"


def test_picking_from_a_stack_uncovers_the_block_below():
    model, _, _ = _stack_three()
    bx, by = START["blue"]
    frame = {"red": seen("red", bx, by, 2), "yellow": seen("yellow", *START["yellow"], 1)}
    frame["green"] = seen("green", -0.15, 0.08, 1)
    model, outcome = update(model, "green", Target(-0.15, 0.08, 0, None), frame, CAL)
    assert outcome.stable and outcome.next_state == 1
    assert model.heights() == {"red": 2, "green": 1, "blue": 1, "yellow": 1}
    assert model.blocks["red"].visible


def test_a_block_lost_by_perception_is_missing_and_kept():
    model = start_model()
    frame = {c: seen(c, *START[c], 1) for c in ("red", "green", "blue")}
    new, outcome = refresh(model, frame, CAL)
    assert outcome.missing == ("yellow",)
    assert new.blocks["yellow"].x == model.blocks["yellow"].x and not new.blocks["yellow"].visible


def test_refresh_refines_poses_of_blocks_on_top():
    model = start_model()
    frame = {c: seen(c, *START[c], 1) for c in COLOURS}
    frame["red"] = seen("red", START["red"][0] + 0.002, 0.0, 1, angle=10.0)
    new, outcome = refresh(model, frame, CAL)
    assert outcome.moved == () and outcome.missing == ()
    assert new.blocks["red"].x == pytest.approx(START["red"][0] + 0.002, abs=1e-9)
    assert new.blocks["red"].yaw == pytest.approx(np.radians(80.0))


def test_unknown_colour_is_an_error():
    with pytest.raises(WorldModelError, match="purple"):
        refresh(start_model(), {"purple": seen("purple", 0.0, 0.0, 1)}, CAL)


def test_json_round_trip():
    model, _, _ = _stack_three()
    assert WorldModel.from_dict(model.to_dict()) == model


def test_surfaces_intersect_the_footprints_through_a_stack():
    model = start_model()
    bx, by = START["blue"]
    frame = {c: seen(c, *START[c], 1) for c in ("green", "yellow")}
    frame["red"] = seen("red", bx + 0.01, by, 2)
    model, _ = update(model, "red", Target(bx + 0.01, by, 1, "blue"), frame, CAL)
    by_height = {s.height: s for s in surfaces(model, CAL)}
    assert sorted(s.height for s in surfaces(model, CAL)) == [1, 1, 2]
    stack = by_height[2]
    # 25 mm faces at 2 blocks' height span 25 * 1.2 / (1.2 - 0.05) ≈ 26 px; 10 mm overlap lost
    assert 24 <= stack.top.any(axis=0).sum() <= 28
    assert 13 <= stack.support.any(axis=0).sum() <= 17
    assert not (stack.support & ~stack.top).any()
    cols = np.flatnonzero(stack.support.any(axis=0))
    u_blue_right = CAL.table_to_pixel(np.array([bx + BLOCK_SIZE / 2, by, 2 * BLOCK_SIZE]))[0]
    assert abs(cols.max() - u_blue_right) <= 1


def test_a_falling_block_landing_on_a_neighbour_leaves_it_a_sliver():
    model = start_model()
    gx, gy = START["green"]
    # red falls onto green, 8 mm off its centre: an 8 mm strip of green still shows
    frame = {c: seen(c, *START[c], 1) for c in ("blue", "yellow")}
    frame["red"] = seen("red", gx + 0.008, gy, 2)
    frame["green"] = seen("green", gx - 0.0085, gy, 1, area=200)
    model, outcome = update(model, "red", Target(*START["blue"], 1, "blue"), frame, CAL)
    assert not outcome.stable and outcome.moved == ()
    assert model.blocks["red"].below == "green"
    assert model.blocks["green"].x == pytest.approx(gx, abs=1e-9)
