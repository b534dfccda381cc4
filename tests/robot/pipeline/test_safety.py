"""The safety monitor: workspace, finger clearance, adjustments and vetoes."""

import math

import numpy as np

from jaxcur.robot.backends.sim import SIM_WORKSPACE
from jaxcur.robot.geometry import BLOCK_SIZE
from jaxcur.robot.pipeline.memory import BlockBelief, WorldModel
from jaxcur.robot.pipeline.safety import SafetyMonitor, block_footprint, fingers, overlap
from jaxcur.robot.seams import Workspace

B = BLOCK_SIZE


def model(*blocks):
    return WorldModel({b.colour: b for b in blocks})


def floor(colour, x, y, yaw=0.0):
    return BlockBelief(colour, x, y, yaw, 1, None, True)


def test_overlap_matches_a_point_sampling_reference():
    rng = np.random.default_rng(0)
    for _ in range(300):
        a = floor("a", *rng.uniform(-0.03, 0.03, 2), rng.uniform(0, math.pi))
        b = floor("b", *rng.uniform(-0.03, 0.03, 2), rng.uniform(0, math.pi))
        pa, pb = block_footprint(a), block_footprint(b)
        # reference: sample points in a; any inside b (by half-plane tests) means overlap
        grid = np.linspace(0, 1, 41)
        u, v = np.meshgrid(grid, grid)
        pts = pa[0] + u.reshape(-1, 1) * (pa[1] - pa[0]) + v.reshape(-1, 1) * (pa[3] - pa[0])
        edges = np.roll(pb, -1, axis=0) - pb
        cross = edges[:, 0] * (pts[:, None, 1] - pb[:, 1]) - edges[:, 1] * (
            pts[:, None, 0] - pb[:, 0]
        )
        inside = (cross >= -1e-12).all(axis=1) | (cross <= 1e-12).all(axis=1)
        centre_gap = math.hypot(a.x - b.x, a.y - b.y)
        if inside.any():
            assert overlap(pa, pb)
        elif centre_gap > B * math.sqrt(2) + 1e-9:
            assert not overlap(pa, pb)


def test_free_pick_and_place_pass_untouched():
    world = model(floor("red", -0.1, 0.0), floor("blue", 0.1, 0.0))
    monitor = SafetyMonitor(SIM_WORKSPACE)
    pick = monitor.check_pick(world, "red")
    assert pick.allowed and pick.interventions == () and pick.yaw == 0.0
    place = monitor.check_place(world, 0.0, 0.0, 0, "red")
    assert place.allowed and place.interventions == ()


def test_a_neighbour_at_the_fingers_turns_the_gripper():
    # blue touches red on red's +x face: the fingers (along x at yaw 0) would hit it
    world = model(floor("red", 0.0, 0.0), floor("blue", B + 0.0005, 0.0))
    verdict = SafetyMonitor(SIM_WORKSPACE).check_pick(world, "red")
    assert verdict.allowed and verdict.yaw == math.pi / 2
    assert verdict.interventions[0]["kind"] == "turn_gripper"
    assert verdict.interventions[0]["obstacles"] == ["blue"]
    for finger in fingers(verdict.x, verdict.y, verdict.yaw, 0.0):
        assert not overlap(finger, block_footprint(world.blocks["blue"]))


def test_neighbours_on_all_sides_veto_the_pick():
    g = B + 0.0005
    world = model(
        floor("red", 0.0, 0.0),
        floor("blue", g, 0.0),
        floor("green", 0.0, g),
        floor("yellow", -g, -g + 0.004),
    )
    world = model(*world.blocks.values(), floor("white", -g, 0.0), floor("black", 0.0, -g))
    verdict = SafetyMonitor(SIM_WORKSPACE).check_pick(world, "red")
    assert not verdict.allowed
    assert verdict.interventions[-1]["kind"] == "veto_clearance"


def test_outside_the_workspace_is_vetoed_before_any_move():
    world = model(floor("red", 0.0, 0.0))
    small = Workspace(x=(-0.05, 0.05), y=(-0.05, 0.05), z=(0.0, 0.3))
    verdict = SafetyMonitor(small).check_place(world, 0.2, 0.0, 0, "red")
    assert not verdict.allowed and verdict.interventions[0]["kind"] == "veto_workspace"


def test_a_taller_neighbour_under_the_held_block_vetoes_the_place():
    tower = [floor("red", 0.02, 0.0), BlockBelief("blue", 0.02, 0.0, 0.0, 2, "red", True)]
    world = model(*tower, floor("green", -0.1, 0.0))
    verdict = SafetyMonitor(SIM_WORKSPACE).check_place(world, 0.0, 0.0, 0, "green")
    assert not verdict.allowed
    assert verdict.interventions[-1]["obstacles"] == ["blue", "red"]


def test_a_nudge_never_leaves_the_workspace():
    world = model(floor("red", 0.0, 0.0), floor("blue", -0.03, 0.0), floor("green", 0.0, -0.032))
    nudged = SafetyMonitor(SIM_WORKSPACE).check_pick(world, "red")
    assert nudged.allowed and (nudged.x, nudged.y) == (0.0, 0.003)
    edge = Workspace(x=(-0.2, 0.2), y=(-0.2, 0.001), z=(0.0, 0.3))  # red inside, 1 mm in
    verdict = SafetyMonitor(edge).check_pick(world, "red")
    assert not verdict.allowed and verdict.interventions[-1]["kind"] == "veto_clearance"


def test_a_rigs_clearance_widens_the_fingers_way():
    """An articulated arm's open fingers reach farther than the modelled ones (`Rig.clearance`):
    a neighbour 15 mm from the block clears the monitor's fingers, not 10 mm more."""
    world = model(floor("red", 0.0, 0.0), floor("blue", B + 0.015, 0.0))
    assert SafetyMonitor(SIM_WORKSPACE).check_pick(world, "red").yaw == 0.0
    wide = SafetyMonitor(SIM_WORKSPACE, clearance=0.01).check_pick(world, "red")
    assert wide.allowed and wide.yaw == math.pi / 2
    assert wide.interventions[0] == {
        "kind": "turn_gripper",
        "move": "pick",
        "block": "red",
        "obstacles": ["blue"],
    }
