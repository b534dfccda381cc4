"""The MuJoCo stand-in: scene, camera, gripper, and stability decided by the physics."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from jaxcur.core.checks import ConfigError
from jaxcur.robot.backends.sim import Sim, SimArm, SimCamera, SimConfig
from jaxcur.robot.geometry import BLOCK_SIZE, IMAGE_SHAPE
from jaxcur.robot.seams import Arm, Camera, CameraError, WorkspaceError

HALF = BLOCK_SIZE / 2


@pytest.fixture
def sim():
    world = Sim(SimConfig(placement_noise=0.0))
    yield world
    world.close()


def _spread(sim, keep=()):
    """Moves every block not in `keep` to its own far corner of the table."""
    corners = [(-0.15, 0.1), (0.15, 0.1), (-0.15, -0.1), (0.15, -0.1)]
    for colour, (x, y) in zip(sim.colours, corners, strict=True):
        if colour not in keep:
            sim.set_block(colour, x, y, HALF)


def _place_on(sim, colour, base, dx, dy, yaw=0.0):
    """Picks `colour` from the floor and releases it 1 mm above `base`, offset by (dx, dy)."""
    arm = SimArm(sim)
    start = sim.block_pose(colour).position
    arm.reach(start[0], start[1], 0.08, 0.0)
    arm.move_down(start[2])
    assert arm.grasp()
    arm.move_up(0.08)
    target = sim.block_pose(base).position
    arm.reach(target[0] + dx, target[1] + dy, 0.08, yaw)
    arm.move_down(target[2] + BLOCK_SIZE + 0.001)
    arm.release()
    arm.move_out_of_view()
    sim.settle()


def test_backends_satisfy_the_seams(sim):
    assert isinstance(SimCamera(sim), Camera)
    assert isinstance(SimArm(sim), Arm)


def test_snapshot_is_an_rgb_frame(sim):
    image = SimCamera(sim).snapshot()
    assert image.shape == IMAGE_SHAPE and image.dtype == np.uint8
    assert image.std() > 5  # not a blank frame: blocks on a grey table


def test_segmentation_shows_each_top_face(sim):
    _spread(sim)
    seg = sim.segmentation()
    for i in range(len(sim.colours)):
        # a 25 mm face seen from 1.2 m covers about 25 × 25 px
        assert 500 < (seg == i).sum() < 800
    sim.set_block(sim.colours[1], *sim.block_pose(sim.colours[0]).position[:2], 3 * HALF)
    seg = sim.segmentation()
    assert (seg == 0).sum() == 0  # now covered by block 1


def test_centred_cube_stays_and_offcentre_cube_falls_every_time(sim):
    rng = np.random.default_rng(0)
    base, top = sim.colours[0], sim.colours[1]
    for trial in range(4):
        yaw = rng.uniform(-0.2, 0.2)
        direction = [(1, 0), (0, 1), (-1, 0), (0, -1)][trial]
        for offset, stays in ((0.0, True), (0.015, False)):
            _spread(sim, keep=())
            sim.set_block(base, 0.0, 0.0, HALF)
            sim.settle(0.2)
            jitter = rng.uniform(-0.0005, 0.0005, 2)
            dx, dy = np.array(direction) * offset + jitter
            _place_on(sim, top, base, dx, dy, yaw)
            z = sim.block_pose(top).position[2]
            if stays:
                assert z == pytest.approx(3 * HALF, abs=0.001), (trial, offset)
            else:
                assert z < 2 * HALF, (trial, offset)  # on the floor, not on the base


def test_weld_carries_the_block_and_release_drops_it(sim):
    _spread(sim)
    colour = sim.colours[2]
    arm = SimArm(sim)
    x, y, z = sim.block_pose(colour).position
    arm.reach(x, y, 0.08, 0.0)
    arm.move_down(z)
    assert arm.grasp() and sim.held == colour
    arm.move_up(0.1)
    assert sim.block_pose(colour).position[2] == pytest.approx(0.1, abs=1e-3)
    arm.reach(0.0, 0.0, 0.1, 0.3)
    arm.move_down(HALF + 0.001)
    arm.release()
    pose = sim.block_pose(colour)
    assert sim.held is None and pose.upright
    np.testing.assert_allclose(pose.position, [0.0, 0.0, HALF], atol=1e-3)


def test_grasp_on_empty_floor_holds_nothing(sim):
    _spread(sim)
    arm = SimArm(sim)
    arm.reach(0.0, 0.0, 0.05, 0.0)
    arm.move_down(HALF)
    assert not arm.grasp() and sim.held is None


def test_placement_noise_scatters_the_release_point():
    world = Sim(SimConfig(placement_noise=0.002))
    try:
        _spread(world)
        colour = world.colours[0]
        arm = SimArm(world, seed=3)
        x, y, z = world.block_pose(colour).position
        arm.reach(x, y, 0.06, 0.0)
        arm.move_down(z)
        assert arm.grasp()
        arm.reach(0.0, 0.0, 0.06, 0.0)
        grip = world.gripper_position
        assert 1e-5 < np.hypot(grip[0], grip[1]) < 0.01
    finally:
        world.close()


def test_workspace_is_checked_before_moving(sim):
    arm = SimArm(sim)
    before = sim.gripper_position
    with pytest.raises(WorkspaceError, match="outside the workspace"):
        arm.reach(1.0, 0.0, 0.1, 0.0)
    np.testing.assert_array_equal(sim.gripper_position, before)


def test_camera_noise_and_dropped_frames(sim):
    noisy = Sim(SimConfig(image_noise=8.0, light_jitter=0.3))
    try:
        clean = SimCamera(sim).snapshot().astype(float)
        frame = SimCamera(noisy, seed=1).snapshot().astype(float)
        assert 4.0 < np.std(frame - clean) < 20.0
    finally:
        noisy.close()
    camera = SimCamera(sim)
    camera.fail_next = True
    with pytest.raises(CameraError):
        camera.snapshot()
    assert camera.snapshot().shape == IMAGE_SHAPE


@pytest.mark.parametrize(
    ("key", "value"),
    [("fovy", 0.0), ("placement_noise", -1.0), ("timestep", 0.0), ("colours", {"red": (2, 0, 0)})],
)
def test_bad_config_names_the_key(key, value):
    with pytest.raises(ConfigError, match=key.split(".")[0]):
        SimConfig(**{key: value})
