"""The SO-101 backend: frames, joint limits and its config by hand; the shipped rig against
the SO-101's kinematics; then `SO101Arm` over the real `FeetechBus` (pyserial) to the fake
bus on a pty (`simtools.fake_feetech`, `KinematicServo`s): every primitive, refusals that
send no goal, a move that times out, a grasp of a block and one of nothing, every bus
failure mid-move, the checks at connect; the rig and the dry run through `jaxcur-play`.

The fake records every packet it is sent, so "nothing moved" is checked as "no goal was
written", and "torque left on" as "no torque-off was written" plus Torque_Enable read back.
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from jaxcur.config import from_mapping
from jaxcur.core.checks import ConfigError
from jaxcur.robot.backends.feetech import (
    GOAL_POSITION,
    GOAL_VELOCITY,
    OPERATING_MODE,
    TORQUE_ENABLE,
    ChecksumError,
    FeetechBus,
    Instruction,
    NoResponseError,
    PortLostError,
    Register,
    ServoError,
    ServoFault,
)
from jaxcur.robot.backends.feetech_calibration import (
    MotorCalibration,
    percent_to_ticks,
    radians_to_ticks,
    save_calibration,
    ticks_to_percent,
    ticks_to_radians,
)
from jaxcur.robot.backends.so101 import (
    MOTORS,
    SO101Arm,
    SO101Config,
    arm_to_table,
    joint_limits,
    table_to_arm,
    unreachable,
)
from jaxcur.robot.geometry import BLOCK_SIZE, BasePose
from jaxcur.robot.kinematics import so101
from jaxcur.robot.pipeline import motor
from jaxcur.robot.play import PlayConfig
from jaxcur.robot.seams import Arm, ArmError, Workspace, WorkspaceError
from jaxcur.robot.simtools.fake_feetech import FakeFeetechBus, KinematicServo, so101_servos
from tests import entry
from tests.robot.backends.test_feetech_calibration import LEROBOT_FILE

ROOT = Path(__file__).resolve().parents[3]
FAST = 20_000.0  # ticks/s: a waypoint is reached within a poll
TIMEOUT = 0.02  # s a bus request waits: the fake answers in well under a millisecond
IDS = list(range(1, 7))


def calibration(**motors: dict) -> dict[str, MotorCalibration]:
    """The LeRobot file of test_feetech_calibration (a real arm's), motors changed."""
    raw = json.loads(LEROBOT_FILE)
    for name, change in motors.items():
        raw[name].update(change)
    return {name: MotorCalibration(**fields) for name, fields in raw.items()}


@contextlib.contextmanager
def so101_arm(
    tmp_path: Path,
    *,
    speed: float = FAST,
    cal: dict[str, MotorCalibration] | None = None,
    held: dict[str, MotorCalibration] | None = None,
    servos: dict | None = None,
    **config: object,
) -> Iterator[tuple[FakeFeetechBus, SO101Arm, dict]]:
    """A fake SO-101 holding `held` (default: `cal`, default: the LeRobot file), and an
    unconnected arm on its pty whose calibration file is `cal`."""
    cal = cal or calibration()
    path = tmp_path / "follower.json"
    save_calibration(cal, path)
    servos = servos if servos is not None else so101_servos(cal, speed=speed)
    with FakeFeetechBus(servos, calibration=held or cal) as fake:
        settings = {"port": fake.port, "calibration": str(path), "bus_timeout": TIMEOUT}
        arm = SO101Arm(SO101Config(**(settings | config)))  # type: ignore[arg-type]
        try:
            yield fake, arm, servos
        finally:
            arm.close()


def register_writes(
    fake: FakeFeetechBus, register: Register = GOAL_POSITION, since: int = 0
) -> list[dict[int, int]]:
    """The values of `register` written after the first `since` packets: id -> value, a dict
    a packet (SYNC WRITE or WRITE)."""
    writes = []
    for packet in fake.received()[since:]:
        params = packet.params
        if packet.code == Instruction.SYNC_WRITE and params[0] == register.address:
            size = params[1]
            writes.append(
                {
                    params[k]: register.decode(params[k + 1 : k + 1 + size])
                    for k in range(2, len(params), size + 1)
                }
            )
        if packet.code == Instruction.WRITE and params[0] == register.address:
            writes.append({packet.servo_id: register.decode(params[1 : 1 + register.size])})
    return writes


def goal_writes(fake: FakeFeetechBus, since: int = 0) -> list[dict[int, int]]:
    """The goal positions written after the first `since` packets."""
    return register_writes(fake, GOAL_POSITION, since)


def torque_off_written(fake: FakeFeetechBus) -> bool:
    return any(
        p.code == Instruction.WRITE and p.params[0] == TORQUE_ENABLE.address and p.params[1] == 0
        for p in fake.received()
    )


def torque_read_back(fake: FakeFeetechBus) -> dict[int, int]:
    with FeetechBus.open(fake.port, timeout=TIMEOUT) as bus:
        return bus.sync_read(TORQUE_ENABLE, IDS)


def table_pose(arm: SO101Arm, ticks: dict[int, int]) -> tuple[float, float, float, float]:
    """Where forward kinematics puts the grasp point for these joint goals."""
    q = [ticks_to_radians(ticks[arm.calibration[n].id], arm.calibration[n]) for n in so101.JOINTS]
    return arm_to_table(*so101.forward(tuple(q)), arm.config.base)  # type: ignore[arg-type]


def later(seconds: float, action) -> threading.Timer:
    timer = threading.Timer(seconds, action)
    timer.start()
    return timer


# --- frames, limits, config ---------------------------------------------------------------


def test_table_to_arm_by_hand_and_back():
    base = BasePose(x=0.0, y=-0.2, z=0.07, yaw=math.pi / 2)  # the arm's x along table y
    x, y, z, yaw = table_to_arm(0.05, 0.0, 0.1, 0.3, base)
    assert (x, y, z) == pytest.approx((0.2, -0.05, 0.03))
    assert yaw == pytest.approx(0.3 - math.pi / 2)
    rng = np.random.default_rng(3)
    for _ in range(100):
        base = BasePose(*rng.uniform(-0.3, 0.3, 3), yaw=rng.uniform(-math.pi, math.pi))
        pose = (*rng.uniform(-0.3, 0.3, 3), rng.uniform(-math.pi, math.pi))
        assert arm_to_table(*table_to_arm(*pose, base), base) == pytest.approx(pose)


def test_joint_limits_are_the_model_within_the_calibration():
    limits = joint_limits(calibration())
    # the file's lift range is +-1.853 rad, wider than the model's +-1.745: the model binds
    assert limits.lower[1] == so101.LIMITS.lower[1] and limits.upper[1] == so101.LIMITS.upper[1]
    # a pan range of 1848-2202 ticks is +-0.27 rad, narrower: the calibration binds
    narrow = joint_limits(calibration(shoulder_pan={"range_min": 1848, "range_max": 2202}))
    assert narrow.upper[0] == pytest.approx(177 * 2 * math.pi / 4095)
    assert narrow.lower[0] == pytest.approx(-narrow.upper[0])
    assert narrow.lower[1:] == limits.lower[1:]
    inverted = joint_limits(calibration(shoulder_pan={"drive_mode": 1, "range_min": 1848}))
    assert inverted.lower[0] == pytest.approx(-inverted.upper[0])  # drive mode 1: the same


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"calibration": ""}, "so101.calibration='' is not allowed: expected the path of"),
        ({"calibration": "???"}, r"so101.calibration='\?\?\?'"),
        ({"port": ""}, "so101.port='' is not allowed: expected a serial port path"),
        ({"tolerance": 0}, "so101.tolerance=0 is not allowed"),
        ({"speed": -1}, r"so101.speed=-1 is not allowed: expected an integer in \[0, 32767\]"),
        ({"acceleration": 300}, r"so101.acceleration=300 .* \[0, 254\]"),
        ({"move_timeout": 0}, "so101.move_timeout=0 is not allowed: expected a number > 0"),
        ({"park": (0.0, -0.2, 0.12, 0.0)}, "so101.park=.* inside so101.workspace"),
        ({"gripper_open": 120.0}, "so101.gripper_open=120.0 .* 0-100"),
        ({"grasp_margin": 85.0}, r"so101.grasp_margin=85.0 .* \|gripper_open - gripper_closed"),
        ({"base": {"x": "a"}}, "so101.base"),
    ],
)
def test_a_bad_config_value_is_named(change, named):
    raw = {"calibration": "follower.json"} | change
    with pytest.raises(ConfigError, match=named):
        from_mapping(SO101Config, raw, "so101")


def test_an_unknown_key_and_a_calibration_without_a_motor_are_named(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown config key 'so101.prot'"):
        from_mapping(SO101Config, {"prot": "/dev/ttyACM0"}, "so101")
    path = tmp_path / "follower.json"
    save_calibration({k: v for k, v in calibration().items() if k != "wrist_roll"}, path)
    with pytest.raises(ConfigError, match=rf"{path}: no motor \['wrist_roll'\]"):
        SO101Arm(SO101Config(calibration=str(path)))
    with pytest.raises(ConfigError, match="cannot read it"):
        SO101Arm(SO101Config(calibration=str(tmp_path / "missing.json")))


# --- the shipped rig reaches what play asks ----------------------------------------------


def shipped() -> tuple[SO101Config, tuple[float, float]]:
    raw = OmegaConf.to_container(OmegaConf.load(ROOT / "jaxcur/configs/robot/so101.yaml"))
    section = dict(raw["robot"]["so101"]) | {"calibration": "follower.json"}
    return from_mapping(SO101Config, section, "so101"), tuple(raw["play_area"])


def test_the_shipped_rig_is_the_default_and_its_box_is_in_reach():
    """so101.yaml's base, box and park pose are SO101Config's defaults; the box grown by
    5 mm on every side, sampled every 5 mm and at 12 yaws, is reached top-down with the
    model's joint limits, as are the heights play moves to (grasp and release at one to
    three blocks, the travel height), and the play area lies in the box."""
    config, play_area = shipped()
    assert config == SO101Config(calibration="follower.json")
    box = config.workspace
    grown = [np.arange(low - 0.005, high + 0.0051, 0.005) for low, high in (box.x, box.y)]
    heights = [box.z[0] - 0.005, box.z[1] + 0.005, PlayConfig().motor.travel_height]
    heights += [motor.grasp_z(k * BLOCK_SIZE) for k in (1, 2, 3)]
    heights += [motor.release_z(k * BLOCK_SIZE, PlayConfig().motor) for k in (0, 1, 2)]
    points = [(x, y, z) for x in grown[0] for y in grown[1] for z in heights]
    yaws = [k * math.pi / 12 for k in range(12)]
    assert unreachable(points, config.base, yaws=yaws) == []
    assert unreachable([config.park[:3]], config.base, yaws=[config.park[3]]) == []
    assert box.contains(play_area[0], play_area[1], box.z[0])
    assert PlayConfig().motor.travel_height <= box.z[1]


def test_the_shipped_rig_does_not_reach_the_stand_ins_play_area():
    """Why so101.yaml sets play_area: the SO-101 reaches a ring 0.085-0.25 m round its pan
    axis, and the stand-in's play area (0.28 x 0.20 m) does not fit in it: its far corners,
    0.3 m from the pan axis, are out of reach on the floor."""
    config, _ = shipped()
    ax, ay = PlayConfig().play_area
    corners = [(sx * ax, sy * ay, 0.0125) for sx in (-1, 1) for sy in (-1, 1)]
    far = [(x, y, z, 0.0) for x, y, z in corners if y > 0]
    assert unreachable(corners, config.base, yaws=[0.0]) == far


# --- the arm over the fake bus ------------------------------------------------------------


def test_connect_checks_the_servos_and_moves_nothing(tmp_path):
    with so101_arm(tmp_path) as (fake, arm, servos):
        assert isinstance(arm, Arm)
        before = {i: s.present_position() for i, s in servos.items() if i != 6}
        arm.connect()
        assert torque_read_back(fake) == dict.fromkeys(IDS, 1)
        assert arm.joints() == pytest.approx((0.0,) * 5, abs=2e-3)  # the fake's mid-range
        assert {i: s.present_position() for i, s in servos.items() if i != 6} == before
        assert arm.gripper() == pytest.approx(80.0, abs=1.0)  # opened, the joints still
        pings = [p.servo_id for p in fake.received() if p.code == Instruction.PING]
        assert pings == IDS


def test_every_primitive_moves_along_straight_lines(tmp_path):
    """Pick a block and place it, as `pipeline.motor` does: every pose reached is read back
    within 1 mm; every goal of a vertical move lies on the vertical, and `reach` goes up,
    across and down, never lower than its ends."""
    with so101_arm(tmp_path) as (fake, arm, servos):
        arm.connect()
        arm.move_out_of_view()  # from the fake's mid-range pose: one joint-space move
        assert arm.position()[:3] == pytest.approx(arm.config.park[:3], abs=1e-3)
        servos[6].stall_at(percent_to_ticks(62.5, arm.calibration["gripper"]))  # 25 mm
        config = PlayConfig().motor
        seen = len(fake.received())
        assert motor.pick(arm, 0.05, 0.03, BLOCK_SIZE, 0.4, config)
        poses = [table_pose(arm, ticks) for ticks in goal_writes(fake, seen) if 1 in ticks]
        down = [p for p in poses if abs(p[0] - 0.05) < 1e-3 and abs(p[1] - 0.03) < 1e-3]
        assert min(p[2] for p in down) == pytest.approx(motor.grasp_z(BLOCK_SIZE), abs=1e-3)
        for x, y, z, _ in poses:  # up at the park, across at travel height, down at the block
            assert z >= motor.grasp_z(BLOCK_SIZE) - 1e-3
            assert z > config.travel_height - 1e-3 or (
                abs(x - 0.05) < 1e-3 and abs(y - 0.03) < 1e-3
            )
        assert len(down) >= 5  # the 0.1075 m descent in waypoints of at most 2 cm
        assert arm.position() == pytest.approx((0.05, 0.03, config.travel_height, 0.4), abs=1e-3)
        servos[6].stall_at(None)  # the block is released, the fingers free again
        motor.place(arm, -0.04, 0.02, 0.0, 0.0, config)
        assert arm.position()[:3] == pytest.approx(arm.config.park[:3], abs=1e-3)
        assert arm.gripper() == pytest.approx(80.0, abs=1.0)
        assert not torque_off_written(fake)


def test_each_waypoints_joints_get_speeds_that_bring_them_in_together(tmp_path):
    """Before each waypoint's goals, one SYNC WRITE of Goal_Velocity: the joint that turns
    farthest from the last waypoint at `speed`, each other in proportion to its turn (at
    least 1 tick/s), so that all arrive together."""
    with so101_arm(tmp_path) as (fake, arm, _):
        arm.connect()
        arm.move_out_of_view()
        seen = len(fake.received())
        previous = {i: g for i, g in goal_writes(fake)[-1].items()}
        arm.reach(0.05, 0.03, 0.06, 0.4)
        goals, speeds = goal_writes(fake, seen), register_writes(fake, GOAL_VELOCITY, seen)
        assert len(goals) == len(speeds) > 3
        for goal, speed in zip(goals, speeds, strict=True):
            assert sorted(speed) == sorted(goal) == [1, 2, 3, 4, 5]  # the joints, no gripper
            turns = {i: abs(goal[i] - previous[i]) for i in goal}
            far = max(turns.values())
            assert max(speed.values()) == arm.config.speed
            for i, turn in turns.items():
                assert speed[i] == max(1, round(arm.config.speed * turn / far))
            previous = goal


def test_a_vertical_move_checks_its_direction_and_needs_a_known_pose(tmp_path):
    with so101_arm(tmp_path) as (_, arm, _):
        arm.connect()
        with pytest.raises(ArmError, match=r"move_down\(z=0\.0500\) needs a top-down pose"):
            arm.move_down(0.05)  # the fake's mid-range pose is no top-down one
        arm.reach(0.0, 0.0, 0.08, 0.0)
        with pytest.raises(ArmError, match=r"move_down\(z=0\.1000\) is above the gripper"):
            arm.move_down(0.1)
        with pytest.raises(ArmError, match=r"move_up\(z=0\.0500\) is below the gripper"):
            arm.move_up(0.05)
        with pytest.raises(ArmError, match="not connected"):
            SO101Arm(arm.config).reach(0.0, 0.0, 0.08, 0.0)


def test_a_target_out_of_reach_is_refused_before_any_goal(tmp_path):
    """Outside the box, or inside it but out of the arm's reach (a config with a wider box),
    or reachable by the model but not within the calibration's pan range: WorkspaceError,
    and no goal was written."""
    wide = Workspace(x=(-0.3, 0.3), y=(-0.1, 0.3), z=(0.0, 0.2))
    narrow = calibration(shoulder_pan={"range_min": 1848, "range_max": 2202})  # +-0.27 rad
    for cal, config, target, message in (
        (None, {}, (0.2, 0.0, 0.05, 0.0), "outside the workspace"),
        (None, {"workspace": wide}, (0.25, 0.25, 0.02, 0.0), "out of the SO-101's top-down"),
        (None, {"workspace": wide}, (0.0, 0.0, 0.19, 0.0), "out of the SO-101's top-down"),
        (narrow, {}, (0.09, 0.06, 0.05, 0.0), "within its joint limits"),
    ):
        with so101_arm(tmp_path, cal=cal, **config) as (fake, arm, _):
            arm.connect()
            arm.reach(0.0, -0.06, 0.12, 0.0)
            seen = len(fake.received())
            with pytest.raises(WorkspaceError, match=message):
                arm.reach(*target)
            assert goal_writes(fake, seen) == []
            arm.reach(0.0, -0.06, 0.08, 0.0)  # the arm still plays after a refusal


def test_a_move_that_does_not_arrive_times_out_naming_the_joint_torque_on(tmp_path):
    """The elbow meets an obstacle: after `move_timeout` an ArmError names it and how far
    it is from its goal, every joint is told to hold where it stopped, torque stays on."""
    with so101_arm(tmp_path, move_timeout=0.3) as (fake, arm, servos):
        arm.connect()
        arm.move_out_of_view()
        target = (0.0, 0.05, 0.03, 0.0)
        q = so101.inverse(*table_to_arm(*target, arm.config.base), arm.joints(), arm.limits)
        goal = radians_to_ticks(q[2], arm.calibration["elbow_flex"])
        elbow = servos[3].present_position()
        servos[3].stall_at(elbow + int(math.copysign(20, goal - elbow)))  # on its way there
        start = time.monotonic()
        with pytest.raises(ArmError, match=r"did not reach .* in 0\.3 s") as raised:
            arm.reach(*target)
        assert 0.3 <= time.monotonic() - start < 1.5
        message = str(raised.value)
        assert "elbow_flex" in message and "ticks" in message and "torque on" in message
        assert "shoulder_pan" not in message  # it arrived
        assert torque_read_back(fake) == dict.fromkeys(IDS, 1)  # (answered: all recorded)
        held = goal_writes(fake)[-1]
        assert held[3] == servos[3].present_position()  # holds where it stopped
        assert not torque_off_written(fake)


def test_a_grasp_on_a_block_holds_it_and_on_nothing_reads_empty(tmp_path):
    with so101_arm(tmp_path) as (fake, arm, servos):
        arm.connect()
        gripper = arm.calibration["gripper"]
        block = percent_to_ticks(62.5, gripper)  # a 25 mm block between the fingers
        servos[6].stall_at(block, load=800)
        assert arm.grasp() is True
        assert arm.gripper() == pytest.approx(62.5, abs=0.1)
        # it holds 3 % past where the fingers stopped, not full torque to closed
        squeezed = percent_to_ticks(ticks_to_percent(block, gripper) - 3.0, gripper)
        assert goal_writes(fake)[-1] == {6: squeezed}
        servos[6].stall_at(None)
        arm.release()
        assert arm.grasp() is False
        assert arm.gripper() == pytest.approx(0.0, abs=0.6)
        arm.release()
        servos[6].stall_at(servos[6].present_position() - 2)  # jammed: the fingers barely move
        with pytest.raises(ArmError, match="the gripper did not close"):
            arm.grasp()


def test_a_gripper_that_overloads_on_a_block_still_grasps(tmp_path):
    """A stalled gripper may answer with the overload flag: tolerated while it closes; any
    other flag is a fault."""
    with so101_arm(tmp_path) as (fake, arm, servos):
        arm.connect()
        servos[6].stall_at(percent_to_ticks(62.5, arm.calibration["gripper"]))
        fake.fault(6, ServoError.OVERLOAD)
        assert arm.grasp() is True
        fake.fault(6, ServoError.OVERHEAT)
        with pytest.raises(ServoFault, match="servo 6 reports a fault: overheat"):
            arm.release()


@pytest.mark.parametrize("failure", ["silence", "corrupt", "fault", "close"])
def test_a_bus_failure_mid_move_is_an_arm_error_torque_left_on(tmp_path, failure):
    """Injected 0.15 s into a reach that takes about a second: each is an `ArmError`
    subclass naming what failed; nothing switched torque off, and the servos hold their
    last goals (read back where the bus survives; where the port is gone, a servo still
    moves to a goal, which only a servo with torque on does)."""
    raised_as = {
        "silence": (NoResponseError, "servo 3 did not answer"),
        "corrupt": (ChecksumError, "from servo 3 has checksum"),
        "fault": (ServoFault, "servo 3 reports a fault: overload"),
        "close": (PortLostError, "is gone"),
    }[failure]
    with so101_arm(tmp_path, speed=800.0) as (fake, arm, servos):
        arm.connect()
        arm.move_out_of_view()
        inject = {
            "silence": lambda: fake.silence(3),
            "corrupt": lambda: fake.corrupt(3),
            "fault": lambda: fake.fault(3, ServoError.OVERLOAD),
            "close": fake.close,
        }[failure]
        timer = later(0.15, inject)
        with pytest.raises(raised_as[0], match=raised_as[1]) as raised:
            arm.reach(0.09, 0.06, 0.03, 0.0)
        timer.join()
        assert isinstance(raised.value, ArmError)
        assert not torque_off_written(fake)
        goals = goal_writes(fake)[-1]
        if failure == "close":  # no bus to read torque back: a servo with it on still moves
            moved = servos[1].present_position() + 100
            servos[1].write_goal(moved)
            time.sleep(0.3)
            assert servos[1].present_position() == moved
            return
        fake.silence(3, 0)
        fake.corrupt(3, 0)
        fake.fault(3, ServoError(0))
        assert torque_read_back(fake) == dict.fromkeys(IDS, 1)
        with FeetechBus.open(fake.port, timeout=TIMEOUT) as bus:
            assert bus.sync_read(GOAL_POSITION, list(goals)) == goals


def test_connect_refuses_servos_that_do_not_hold_the_calibration(tmp_path):
    held = calibration(elbow_flex={"homing_offset": -1000})
    with so101_arm(tmp_path, held=held) as (fake, arm, _):
        with pytest.raises(ArmError, match=r"do not hold .*follower.json: elbow_flex \(servo 3\)"):
            arm.connect()
        message = "holds homing_offset=-1000, the file -1150"
        with pytest.raises(ArmError, match=message):
            arm.connect()
        assert goal_writes(fake) == [] and arm.bus is None  # nothing written; the bus closed
        assert not any(p.params[:1] == bytes((TORQUE_ENABLE.address,)) for p in fake.received())


def test_connect_refuses_a_missing_servo_a_wrong_mode_and_a_joint_out_of_range(tmp_path):
    cal = calibration()
    servos = so101_servos(cal, speed=FAST)
    del servos[5]
    held = {name: motor for name, motor in cal.items() if name != "wrist_roll"}
    with (
        so101_arm(tmp_path, servos=servos, held=held) as (_, arm, _),
        pytest.raises(NoResponseError, match="servo 5 did not answer"),
    ):
        arm.connect()
    with so101_arm(tmp_path) as (fake, arm, _):
        with FeetechBus.open(fake.port, timeout=TIMEOUT) as bus:
            bus.write(4, OPERATING_MODE, 3)
        with pytest.raises(ArmError, match=r"servo 4 \(wrist_flex\) is in operating mode 3"):
            arm.connect()
    servos = so101_servos(cal, speed=FAST)
    servos[2] = KinematicServo(cal["shoulder_lift"].range_max + 40, speed=FAST)
    with so101_arm(tmp_path, servos=servos) as (fake, arm, _):
        with pytest.raises(ArmError, match=r"shoulder_lift reads 3266 \(range \[811, 3226\]\)"):
            arm.connect()
        assert goal_writes(fake) == []


def test_connect_refuses_a_park_pose_out_of_this_arms_reach(tmp_path):
    narrow = calibration(shoulder_pan={"range_min": 1848, "range_max": 2202})  # +-0.27 rad
    with so101_arm(tmp_path, cal=narrow, park=(0.09, -0.06, 0.12, 0.0)) as (fake, arm, _):
        with pytest.raises(ArmError, match=r"so101.park=\[0.09, -0.06, 0.12, 0.0\] is out of"):
            arm.connect()
        assert goal_writes(fake) == []


def test_shutdown_parks_then_switches_torque_off(tmp_path):
    with so101_arm(tmp_path) as (fake, arm, _):
        arm.connect()
        arm.reach(0.05, 0.0, 0.05, 0.0)
        parked = arm.shutdown()
        assert parked[:3] == pytest.approx(arm.config.park[:3], abs=1e-3)
        assert torque_read_back(fake) == dict.fromkeys(IDS, 0) and arm.bus is None


# --- the rig and the dry run --------------------------------------------------------------


def jaxcur_play(*args: str) -> entry.Done:
    return entry.run("play", *args, cwd=ROOT)


@pytest.mark.parametrize("mode", ["", "power_off", "mismatch"])
def test_the_so101_dry_run_connects_checks_and_parks(tmp_path, mode):
    """`robot=so101 dry_run=true` against the fake bus: no camera, no run written; one JSON
    line; a calibration the servos do not hold is exit code 2 naming it."""
    cal = calibration()
    path = tmp_path / "follower.json"
    save_calibration(cal, path)
    held = calibration(gripper={"range_max": 3400}) if mode == "mismatch" else cal
    with FakeFeetechBus(so101_servos(held, speed=FAST), calibration=held) as fake:
        run = [
            "robot=so101",
            "dry_run=true",
            f"robot.so101.port={fake.port}",
            f"robot.so101.calibration={path}",
            f"hydra.run.dir={tmp_path}/run",
        ]
        done = jaxcur_play(*run, *(["power_off=true"] if mode == "power_off" else []))
        if mode == "mismatch":
            assert done.returncode == 2
            assert "dry run failed: the servos do not hold" in done.stderr
            assert "gripper (servo 6) holds range_max=3400, the file 3446" in done.stderr
            return
        assert done.returncode == 0, done.stderr[-2000:]
        seen = json.loads(done.stdout.strip().splitlines()[-1])
        config, _ = shipped()
        assert seen["dry_run"] == "ok" and seen["port"] == fake.port
        assert seen["parked"] == pytest.approx(list(config.park), abs=2e-3)
        assert seen["joints_before"] == pytest.approx(dict.fromkeys(so101.JOINTS, 0.0), abs=2e-3)
        assert seen["gripper"]["open"] == pytest.approx(80.0, abs=1.0)
        assert seen["gripper"]["closed"] == pytest.approx(0.0, abs=1.0)
        assert seen["unreachable"] == []
        assert seen["torque"] == ("off" if mode else "on")
        assert torque_read_back(fake) == dict.fromkeys(IDS, 0 if mode else 1)
        assert not (tmp_path / "run" / "interactions.parquet").exists()


def test_so101_play_without_a_camera_calibration_is_a_config_error(tmp_path):
    done = jaxcur_play("robot=so101", f"hydra.run.dir={tmp_path}")
    assert done.returncode == 2 and "robot.calibration" in done.stderr


def test_a_dry_run_with_a_gripper_that_stops_short_empty_fails(tmp_path):
    """A closed setting the empty gripper cannot reach reads as a block held: the dry run
    refuses the arm, naming the settings."""
    from jaxcur.robot.backends.so101_rig import so101_dry_run

    cal = calibration()
    path = tmp_path / "follower.json"
    save_calibration(cal, path)
    servos = so101_servos(cal, speed=FAST)
    with FakeFeetechBus(servos, calibration=cal) as fake:
        servos[6].stall_at(percent_to_ticks(30.0, cal["gripper"]))
        robot = {"kind": "so101", "so101": {"port": fake.port, "calibration": str(path)}}
        with pytest.raises(ArmError, match=r"the empty gripper stopped at 30\.0 %"):
            so101_dry_run(robot)
        assert torque_read_back(fake) == dict.fromkeys(IDS, 1)


def test_the_calibration_file_is_read_before_the_bus_is_opened(tmp_path):
    with pytest.raises(ConfigError, match=r"x\.json: cannot read it"):
        SO101Arm(SO101Config(port="/dev/no-such-port", calibration=str(tmp_path / "x.json")))
    path = tmp_path / "follower.json"
    save_calibration(calibration(), path)
    arm = SO101Arm(SO101Config(port="/dev/no-such-port", calibration=str(path)))
    with pytest.raises(ArmError, match="cannot open the servo bus on /dev/no-such-port"):
        arm.connect()


def test_the_motor_names_are_lerobots():
    assert (*so101.JOINTS, "gripper") == MOTORS
    assert dict(zip(MOTORS, IDS, strict=True)) == {n: m.id for n, m in calibration().items()}
