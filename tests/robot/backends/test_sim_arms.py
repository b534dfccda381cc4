"""The stand-in's articulated arms (robot.arm=katana|so101, jaxcur/robot/backends/sim_arms.py).

What each arm reaches over a grid of its play area, from its kinematics alone; the `Arm`
primitives through the servos in MuJoCo: a pick and place ending stable, a refusal before
any motion, a stall against a tower, a grasp on nothing and the injected slip; the servo API
an external driver uses; the park pose out of the camera's view of the play area; the
config, the run identity and short play runs. The ideal arm's own tests are test_sim.py's
and tests/robot/test_play.py's, which pass unchanged.
"""

from __future__ import annotations

import itertools
import math
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pandas as pd
import pytest
import yaml

from jaxcur.config import from_mapping
from jaxcur.core.checks import ConfigError
from jaxcur.robot import rigs
from jaxcur.robot.backends.katana import KatanaConfig
from jaxcur.robot.backends.sim import SIM_WORKSPACE, Sim, SimConfig, scene_xml
from jaxcur.robot.backends.sim_arms import (
    MOUNTS,
    KatanaMount,
    Mount,
    clearance,
    reach,
    reach_solution,
    vertical_path,
)
from jaxcur.robot.backends.sim_articulated import ArticulatedSimArm
from jaxcur.robot.backends.sim_rig import sim_rig, tidy
from jaxcur.robot.geometry import BLOCK_SIZE, FINGER, FINGER_X, MAX_HEIGHT, PLAY_AREA
from jaxcur.robot.kinematics import mjcf
from jaxcur.robot.log import LOG_NAME
from jaxcur.robot.pipeline.motor import MotorConfig, grasp_z, release_z
from jaxcur.robot.pipeline.safety import SafetyConfig
from jaxcur.robot.play import PlayConfig
from jaxcur.robot.rundir import open_player
from jaxcur.robot.seams import Arm, ArmError, Workspace, WorkspaceError
from jaxcur.robot.simtools.faults import FaultConfig
from tests import entry
from tests.robot.test_play import FAULT_SEEN_AS, handled_faults

ROOT = Path(__file__).resolve().parents[3]
ARMS = tuple(MOUNTS)  # katana, so101
TRAVEL = MotorConfig().travel_height
# every height the loop sends: a top block's centre on 0..2 blocks (the picks), a block's
# release over 0..2 blocks (the places), and the travel height
HEIGHTS = sorted(
    {grasp_z((h + 1) * BLOCK_SIZE) for h in range(MAX_HEIGHT)}
    | {release_z(h * BLOCK_SIZE, MotorConfig()) for h in range(MAX_HEIGHT)}
    | {TRAVEL}
)
YAWS = tuple(np.linspace(-math.pi / 2, math.pi / 2, 4, endpoint=False))  # every pi/4, mod pi
HALF = BLOCK_SIZE / 2


@pytest.fixture(params=ARMS)
def sim(request):
    world = Sim(SimConfig(arm=request.param, placement_noise=0.0))
    yield world
    world.close()


def descends(mount: Mount, x: float, y: float, yaw: float) -> bool:
    """A reach from the park pose to (x, y) at travel height, then a continuous vertical
    line down to the workspace's floor: what every pick and place does."""
    q = reach_solution(mount, x, y, TRAVEL, yaw, np.asarray(mount.park))
    if q is None:
        return False
    return not isinstance(vertical_path(mount, x, y, TRAVEL, mount.workspace.z[0], yaw, q), str)


def unreached(mount: Mount, xs, ys, yaws=YAWS) -> list[tuple[float, float, float]]:
    """The (x, y, yaw) of the grid where a pick or place could not be made: no solution at
    one of `HEIGHTS` or no continuous line through them."""
    return [
        (round(x, 3), round(y, 3), round(yaw, 3))
        for x, y, yaw in itertools.product(xs, ys, yaws)
        if not all(mount.solutions(x, y, z, yaw) for z in HEIGHTS) or not descends(mount, x, y, yaw)
    ]


def stack(sim: Sim, x: float, y: float, colours) -> None:
    for level, colour in enumerate(colours):
        sim.set_block(colour, x, y, HALF + level * BLOCK_SIZE)


def clear(sim: Sim, keep=()) -> None:
    """Moves the blocks not in `keep` along the play area's far edge, corner to corner."""
    ax, ay = (a - 0.002 for a in sim.mount.play_area)
    moved = [c for c in sim.colours if c not in keep]
    for colour, x in zip(moved, np.linspace(-ax, ax, len(moved)), strict=True):
        sim.set_block(colour, float(x), ay, HALF)


# --- the config -------------------------------------------------------------------------------


def test_the_arm_is_chosen_in_the_config_and_a_bad_one_is_named():
    assert SimConfig().arm == "ideal" and SimConfig().workspace == SIM_WORKSPACE
    for name, mount in MOUNTS.items():
        assert SimConfig(arm=name).workspace == mount.workspace  # the arm's own box
        assert rigs.play_area({"kind": "sim", "arm": name}) == mount.play_area
    box = Workspace(x=(-0.1, 0.1), y=(-0.05, 0.05), z=(0.01, 0.1))
    assert SimConfig(arm="so101", workspace=box).workspace == box
    assert rigs.play_area({"kind": "sim"}) == PLAY_AREA == rigs.play_area({"kind": "katana"})
    with pytest.raises(ConfigError, match=r"sim\.arm='ur5'.*ideal.*katana.*so101"):
        SimConfig(arm="ur5")
    with pytest.raises(ConfigError, match=r"robot\.arm='ur5'"):
        rigs.play_area({"kind": "sim", "arm": "ur5"})


def test_a_run_records_the_arm_unless_it_is_the_ideal_one():
    """Runs recorded before the arms were the ideal arm's: their identity has no `arm`."""
    ideal = rigs.recorded({"kind": "sim"})
    assert "arm" not in ideal and rigs.recorded({"kind": "sim", "arm": "ideal"}) == ideal
    assert rigs.recorded({"kind": "sim", "arm": "so101"}) == {**ideal, "arm": "so101"}


def test_the_bad_arm_stops_play_before_any_work(tmp_path):
    done = entry.run("play", "robot.arm=ur5", f"hydra.run.dir={tmp_path}", cwd=ROOT)
    assert done.returncode == 2 and "robot.arm='ur5'" in done.stderr
    assert not list(tmp_path.iterdir())


def test_the_ideal_scene_keeps_its_weld_and_an_arm_has_none():
    ideal, so101 = scene_xml(SimConfig()), scene_xml(SimConfig(arm="so101"))
    assert mjcf.physics() in ideal and mjcf.physics() in so101  # one home for the solver
    assert mjcf.physics() in mjcf.scene(mjcf.so101())
    assert (
        'mocap="true" pos="0 -0.35 0.3"' in ideal and "<weld" in ideal and "<actuator" not in ideal
    )
    assert "<weld" not in so101 and 'name="gripper" mocap' not in so101
    world = Sim()
    try:
        assert world.servos == ()
        with pytest.raises(ArmError, match="no servos"):
            world.set_joint_targets({"gripper": 0.0})
    finally:
        world.close()


# --- what each arm reaches: kinematics alone -----------------------------------------------------


@pytest.mark.parametrize("name", ARMS)
def test_each_arm_reaches_its_workspace_at_every_height_and_yaw(name):
    """Over a grid of the workspace box (the play area and a margin), at every yaw mod pi:
    a solution at every height the loop uses, and a continuous line from the travel height
    down to the box's floor after a reach from the park pose."""
    mount = MOUNTS[name]
    ws = mount.workspace
    ax, ay = mount.play_area
    assert ws.x[0] <= -ax and ws.x[1] >= ax and ws.y[0] <= -ay and ws.y[1] >= ay
    assert ws.z[0] <= HEIGHTS[0] and ws.z[1] == TRAVEL
    assert unreached(mount, np.linspace(*ws.x, 5), np.linspace(*ws.y, 4)) == []


@pytest.mark.slow
@pytest.mark.parametrize("name", ARMS)
def test_each_arm_reaches_a_dense_grid_of_its_workspace(name):
    mount = MOUNTS[name]
    ws, yaws = mount.workspace, np.linspace(-math.pi / 2, math.pi / 2, 8, endpoint=False)
    assert unreached(mount, np.linspace(*ws.x, 11), np.linspace(*ws.y, 7), yaws) == []


def test_the_katana_yaml_rig_cannot_go_straight_down_over_the_play_area():
    """Why the stand-in's Katana stands 2 cm farther back on a 0.0985 m riser with its
    gripper tilted 11 degrees, not as configs/robot/katana.yaml stands the real one: there,
    every point of the box has an IK solution, but over much of the play area no branch of
    KNI's IK runs continuously from the travel height down to the floor (a joint flips a
    half turn midway), so a linear move down cannot be made."""
    raw = yaml.safe_load((ROOT / "jaxcur/configs/robot/katana.yaml").read_text())
    real = from_mapping(KatanaConfig, raw["katana"], "katana")
    rig = KatanaMount(base=real.base, pitch=real.pitch)
    xs, ys = np.linspace(-0.14, 0.14, 5), np.linspace(-0.1, 0.1, 5)
    assert all(rig.solutions(x, y, z, 0.0) for x, y, z in itertools.product(xs, ys, HEIGHTS))
    lines = list(itertools.product(xs, ys, YAWS))
    assert len(unreached(rig, xs, ys)) > 0.4 * len(lines)
    assert unreached(MOUNTS["katana"], xs, ys) == []


def test_the_safety_monitor_clears_the_open_fingers_the_palm_and_the_arms_stray():
    """The open pads straddle a block with room for the monitor's nudge where they lean
    nearest it; how far they reach beyond the fingers the monitor models, and the arm's
    stray, widen the monitor's clearance; the palm is no wider than the open pads."""
    nudge = SafetyConfig().nudge
    for name, mount in MOUNTS.items():
        world = Sim(SimConfig(arm=name))
        try:
            assert world.finger_gap() == pytest.approx(mount.open_gap, abs=1e-6)
            t = mount.tilt
            at_top_edge = mount.open_gap / 2 * math.cos(t) - HALF * math.sin(t)  # inner face
            assert at_top_edge - HALF > nudge + mount.deviation
            pads = mount.open_gap / 2 + 2 * FINGER[0]  # their outer faces, off the grasp point
            assert world.model.geom("palm").size[0] <= pads
            assert reach(mount) == pytest.approx(pads * math.cos(t) - (FINGER_X + FINGER[0]))
            assert clearance(mount) == reach(mount) + mount.deviation
        finally:
            world.close()
    assert reach(MOUNTS["so101"]) == pytest.approx(0.0035)  # the pads past the ideal ones


def test_the_grasp_point_keeps_to_its_line_within_the_arms_deviation(sim, monkeypatch):
    arm, mount = ArticulatedSimArm(sim), sim.mount
    clear(sim, keep=())
    (x0, x1), (y0, y1) = mount.workspace.x, mount.workspace.y
    line, worst = [None], [0.0]
    step = sim.step

    def watched(seconds):
        step(seconds)
        if line[0] is not None:
            off = float(np.hypot(*(sim.gripper_position[:2] - line[0])))
            worst[0] = max(worst[0], off)

    monkeypatch.setattr(sim, "step", watched)
    for x, y, yaw in ((0.0, 0.0, 0.0), (x0, y1, 0.7), (x1, y0, -0.7), (x1, y1, 1.5)):
        arm.reach(x, y, TRAVEL, yaw)
        line[0] = np.array([x, y])
        arm.move_down(mount.workspace.z[0])
        arm.move_up(TRAVEL)
        line[0] = None
    assert 0.0 < worst[0] <= mount.deviation


def test_the_rig_calibrates_with_the_arm_in_view_and_widens_the_monitors_clearance(tmp_path):
    config = PlayConfig(interactions=1)
    ideal = sim_rig({"kind": "sim"}, config, tmp_path / "ideal.json")
    points = np.array([[x, y, z] for x in (-0.1, 0.1) for y in (-0.05, 0.05) for z in (0, 0.05)])
    try:
        assert ideal.clearance == 0.0
        for name, mount in MOUNTS.items():
            rig = sim_rig({"kind": "sim", "arm": name}, config, tmp_path / f"{name}.json")
            try:
                assert rig.clearance == clearance(mount)
                assert isinstance(rig.arm, ArticulatedSimArm)
                seen = rig.calibration.table_to_pixel(points)
                assert np.abs(seen - ideal.calibration.table_to_pixel(points)).max() < 0.5
            finally:
                rig.sim.close()
    finally:
        ideal.sim.close()


# --- the primitives, through the servos ---------------------------------------------------------


def test_an_articulated_arm_is_an_arm(sim):
    assert isinstance(ArticulatedSimArm(sim), Arm)
    with pytest.raises(ValueError, match="articulated"):
        ArticulatedSimArm(Sim())


def test_a_pick_and_place_stacks_one_block_on_another(sim):
    arm = ArticulatedSimArm(sim)
    clear(sim, keep=("red", "blue"))
    sim.set_block("red", -0.06, 0.02, HALF, 0.2)
    sim.set_block("blue", 0.05, -0.02, HALF)
    sim.settle(0.2)
    red, blue = sim.block_pose("red"), sim.block_pose("blue").position
    arm.reach(*red.position[:2], TRAVEL, red.yaw)
    arm.move_down(grasp_z(BLOCK_SIZE))
    assert arm.grasp()
    arm.move_up(TRAVEL)
    assert sim.block_pose("red").position[2] > 0.1  # lifted by friction alone
    arm.reach(*blue[:2], TRAVEL, 0.0)
    arm.move_down(release_z(BLOCK_SIZE, MotorConfig()))
    arm.release()
    arm.move_up(TRAVEL)
    arm.move_out_of_view()
    sim.settle()
    on_top, below = sim.block_pose("red"), sim.block_pose("blue")
    assert on_top.upright and on_top.position[2] == pytest.approx(HALF + BLOCK_SIZE, abs=1e-3)
    assert np.linalg.norm(on_top.position[:2] - blue[:2]) < 0.006  # 6 mm: it stands
    assert np.linalg.norm(below.position - blue) < 1e-3
    assert sim.joint_positions()[:-1] == pytest.approx(sim.mount.park, abs=0.01)


def test_a_target_out_of_reach_is_refused_before_any_motion(sim):
    arm = ArticulatedSimArm(sim)
    before, time = sim.data.qpos.copy(), sim.data.time
    with pytest.raises(WorkspaceError, match="outside the workspace"):
        arm.reach(0.0, 0.3, TRAVEL, 0.0)
    everywhere = Workspace(x=(-1.0, 1.0), y=(-1.0, 1.0), z=(0.0, 1.0))
    far = Sim(SimConfig(arm=sim.config.arm, workspace=everywhere))
    try:
        far_before, far_time = far.data.qpos.copy(), far.data.time
        with pytest.raises(WorkspaceError, match="no inverse kinematics solution"):
            ArticulatedSimArm(far).reach(0.0, 0.8, 0.05, 0.0)
        assert far.data.time == far_time and np.array_equal(far.data.qpos, far_before)
    finally:
        far.close()
    assert sim.data.time == time and np.array_equal(sim.data.qpos, before)


def test_a_move_down_into_a_tower_is_an_arm_error(sim):
    """Memory believing a block on the floor where a 3-stack stands: the palm comes down on
    the tower's top, the joints cannot follow their targets, and the move fails."""
    arm = ArticulatedSimArm(sim)
    stack(sim, 0.0, 0.0, ("red", "green", "blue"))
    sim.settle(0.2)
    arm.reach(0.0, 0.0, TRAVEL, 0.0)
    with pytest.raises(ArmError, match=r"stalled|did not settle|mm from the target") as failed:
        arm.move_down(grasp_z(BLOCK_SIZE))
    assert not isinstance(failed.value, WorkspaceError)
    assert sim.block_pose("blue").position[2] > 2 * BLOCK_SIZE  # the tower was in the way


def test_a_grasp_on_nothing_and_an_injected_slip_hold_nothing(sim):
    arm = ArticulatedSimArm(sim)
    clear(sim, keep=("red",))
    sim.set_block("red", 0.0, 0.0, HALF)
    arm.reach(0.06, 0.0, TRAVEL, 0.0)  # empty floor
    arm.move_down(grasp_z(BLOCK_SIZE))
    assert not arm.grasp() and sim.finger_gap() < 0.002
    arm.release()
    arm.move_up(TRAVEL)
    arm.reach(0.0, 0.0, TRAVEL, 0.0)
    arm.move_down(grasp_z(BLOCK_SIZE))
    arm.slip_next = True  # the fault injector's grasp_slip: the fingers close through it
    assert not arm.grasp() and not arm.slip_next
    arm.release()
    assert np.linalg.norm(sim.block_pose("red").position - (0.0, 0.0, HALF)) < 1e-3
    assert arm.grasp()  # the pads touch again
    assert sim.finger_gap() == pytest.approx(BLOCK_SIZE, abs=0.002)


# --- the servos, for an external driver ---------------------------------------------------------


def test_the_servos_are_driven_one_by_one(sim):
    names = sim.servos
    assert len(names) == 6 and names[-1] == "gripper"
    park = np.asarray(sim.mount.park)
    assert sim.joint_positions() == pytest.approx([*park, sim.mount.open_gap], abs=1e-6)
    target = park.copy()
    target[0] += 0.2
    sim.set_joint_targets([*target, sim.mount.open_gap])
    sim.set_joint_targets({"gripper": 0.0})  # by name, the others kept
    sim.step(1.5)
    assert sim.joint_targets() == pytest.approx([*target, 0.0])
    assert sim.joint_positions() == pytest.approx([*target, 0.0], abs=0.005)
    assert np.abs(sim.joint_velocities()).max() < 0.05
    assert not sim.gripper_stalled()  # closed on nothing
    force, speed = sim.servo_limits()
    assert (force > 0).all() and (speed > 0).all()
    assert abs(sim.servo_loads()[-1]) < force[-1]
    with pytest.raises(ValueError, match="unknown servos"):
        sim.set_joint_targets({"elbow": 0.0})
    with pytest.raises(ValueError, match="5 targets for 6 servos"):
        sim.set_joint_targets(target)


def test_the_gripper_stalls_on_a_block(sim):
    arm = ArticulatedSimArm(sim)
    clear(sim, keep=("red",))
    sim.set_block("red", 0.0, 0.0, HALF)
    arm.reach(0.0, 0.0, TRAVEL, 0.0)
    arm.move_down(grasp_z(BLOCK_SIZE))
    assert not sim.gripper_stalled()  # open, at its target
    sim.set_joint_targets({"gripper": 0.0})
    sim.step(0.5)
    force, _ = sim.servo_limits()
    assert sim.gripper_stalled()
    assert sim.finger_gap() == pytest.approx(BLOCK_SIZE, abs=0.002)
    assert sim.servo_loads()[-1] == pytest.approx(-force[-1])  # squeezing as hard as it can


# --- the world around the arm ----------------------------------------------------------------


def test_the_parked_arm_leaves_the_play_area_in_view(sim):
    """The overhead frame with the arm drawn and with it hidden differ nowhere over the
    play area grown by 2 cm: the links stand outside it (they show nearer the image's edge)."""
    clear(sim, keep=())
    shown = sim.render().astype(int)
    arm_geoms = [g for g in range(sim.model.ngeom) if sim.model.geom_contype[g] == 2]
    sim.model.geom_rgba[arm_geoms, 3] = 0.0
    hidden = sim.render().astype(int)
    half = math.tan(math.radians(sim.config.fovy) / 2) * sim.config.camera_height
    scale = 240 / half  # px per m on the table
    ax, ay = (a + 0.02 for a in sim.mount.play_area)
    rows = slice(round(240 - ay * scale), round(240 + ay * scale))
    cols = slice(round(320 - ax * scale), round(320 + ax * scale))
    assert np.abs(shown - hidden)[rows, cols].max() == 0
    assert np.abs(shown - hidden).max() > 0  # the arm is in the frame


def test_the_teacher_tidies_blocks_out_of_the_arms_reach(sim):
    """A block left on the floor outside the workspace but near the play area (which the
    ideal arm, whose box is large, would still reach), or inside it but within a block of
    its edge (where placements on it would leave the box), is laid back in the play area;
    the play area lies a block inside the box, so a block on it stays."""
    ws = sim.workspace
    ax, ay = sim.mount.play_area
    assert (ax, ay) == pytest.approx((ws.x[1] - BLOCK_SIZE, ws.y[1] - BLOCK_SIZE))
    clear(sim, keep=("red",))
    assert tidy(sim, sim.mount.play_area) == []  # the corners of the play area are kept
    for y in (ws.y[1] + 0.01, ws.y[1] - 0.01):
        sim.set_block("red", 0.0, y, HALF)
        events = tidy(sim, sim.mount.play_area)
        assert [(e["block"], e["why"]) for e in events] == [("red", "out of the arm's reach")]
        x, y, _ = sim.block_pose("red").position
        assert abs(x) <= ax + 1e-9 and abs(y) <= ay + 1e-9


# --- play -------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["so101", pytest.param("katana", marks=pytest.mark.slow)])
def test_a_short_play_run_completes_and_only_its_arm_resumes_it(tmp_path, name):
    args = ("interactions=3", "frames=[0]", "progress=false", f"hydra.run.dir={tmp_path}")
    done = entry.run("play", f"robot.arm={name}", *args, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    assert '"interactions": 3' in done.stdout.strip().splitlines()[-1]
    log = pd.read_parquet(tmp_path / LOG_NAME)
    assert list(log["step"]) == [0, 1, 2]
    other = "katana" if name == "so101" else "so101"
    refused = entry.run("play", f"robot.arm={other}", "resume=true", *args, cwd=ROOT)
    assert refused.returncode == 2 and "robot.arm" in refused.stderr


def play(run_dir, name, interactions, resume=False, seed=4, **kwargs):
    robot = {"kind": "sim", "arm": name}
    config = PlayConfig(
        interactions=interactions, play_area=MOUNTS[name].play_area, seed=seed, **kwargs
    )
    player = open_player(
        run_dir, config, rigs.recorded(robot), resume, lambda c: sim_rig(robot, config, c)
    )
    player.run()
    player.rig.sim.close()
    return player


@pytest.mark.slow
@pytest.mark.parametrize("name", ARMS)
def test_injected_faults_are_handled_with_an_arm(tmp_path, name):
    """Seed 3 arms all four kinds in 10 interactions: the slip (the fingers close through
    the block), a knocked block (set by the injector, the arm parked), a lost block and a
    dropped frame; each is seen and handled as with the ideal arm."""
    play(tmp_path, name, 10, seed=3, faults=FaultConfig(rate=0.6))
    log = pd.read_parquet(tmp_path / LOG_NAME)
    assert len(log) == 10
    assert handled_faults(log) == set(FAULT_SEEN_AS)


@pytest.mark.slow
def test_a_resumed_run_repeats_the_uninterrupted_one_with_an_arm(tmp_path):
    play(tmp_path / "whole", "so101", 5)
    play(tmp_path / "split", "so101", 2)
    play(tmp_path / "split", "so101", 5, resume=True)
    volatile = ["wall_s", "host_ms"]
    a = pd.read_parquet(tmp_path / "whole" / LOG_NAME).drop(columns=volatile)
    b = pd.read_parquet(tmp_path / "split" / LOG_NAME).drop(columns=volatile)
    pd.testing.assert_frame_equal(a, b)
