"""The Katana adapter: frames, primitives and safe stops against a fake KNI, and real
ctypes marshalling through a stub library (tests/robot/backends/kni_stub.py)."""

from __future__ import annotations

import ctypes
import dataclasses
import gc
import math

import numpy as np
import pytest

from jaxcur.config import from_mapping
from jaxcur.core.checks import ConfigError
from jaxcur.robot.backends.katana import (
    SIGNATURES,
    BasePose,
    DirectKNI,
    KatanaArm,
    KatanaConfig,
    TPos,
    arm_to_table,
    load_kni,
    table_to_arm,
)
from jaxcur.robot.seams import Arm, ArmError, Workspace, WorkspaceError
from tests.robot.backends import kni_stub

OPEN, CLOSED = 30770, 12240


class FakeKNI:
    """The functions of libkni_wrapper with the same names and arguments, in Python.

    Records every call; `fail[name] = code` makes the next call of `name` return `code`.
    The gripper encoder moves `step` counts per `getEncoder` towards its target: closed
    (`closed`), or `block_at` when a block sits between the fingers. `moves` false makes
    the moves return success without moving (the pose stays).
    """

    def __init__(self, block_at: int | None = None, step: int = 4000) -> None:
        self.calls: list[tuple[str, tuple]] = []
        self.fail: dict[str, int] = {}
        self.pose = (300.0, 0.0, 300.0, math.pi / 2, math.pi, 0.0)
        self.open, self.closed = OPEN, CLOSED
        self.encoder = 20000
        self.target = 20000
        self.block_at = block_at
        self.step = step
        self.motors = 6
        self.moving = True
        self.gripper_present = True
        self.axes = {axis: 1000 * axis for axis in range(1, 6)}
        self.refuse_psi: float | None = None  # moveToPos fails (no IK) for psi above it

    def _status(self, name: str, *args: object) -> int:
        self.calls.append((name, args))
        return self.fail.pop(name, 1)

    def initKatana(self, config_file, ip_address):  # noqa: N802
        return self._status("initKatana", config_file.value, ip_address.value)

    def calibrate(self, axis):
        return self._status("calibrate", axis)

    def allMotorsOn(self):  # noqa: N802
        return self._status("allMotorsOn")

    def allMotorsOff(self):  # noqa: N802
        return self._status("allMotorsOff")

    def openGripper(self):  # noqa: N802
        if self.gripper_present:
            self.target = self.open
        return self._status("openGripper")

    def closeGripper(self):  # noqa: N802
        if self.gripper_present:
            self.target = self.closed if self.block_at is None else self.block_at
        return self._status("closeGripper")

    def _move(self, name, pos, velocity, acceleration):
        p = pos.contents
        values = (p.X, p.Y, p.Z, p.phi, p.theta, p.psi)
        status = self._status(name, values, velocity, acceleration)
        if name == "moveToPos" and self.refuse_psi is not None and p.psi > self.refuse_psi:
            return -1
        if status == 1 and self.moving:
            self.pose = values
        return status

    def moveToPos(self, pos, velocity, acceleration):  # noqa: N802
        return self._move("moveToPos", pos, velocity, acceleration)

    def moveToPosLin(self, pos, velocity, acceleration):  # noqa: N802
        return self._move("moveToPosLin", pos, velocity, acceleration)

    def getPosition(self, pos):  # noqa: N802
        p = pos.contents
        p.X, p.Y, p.Z, p.phi, p.theta, p.psi = self.pose
        return self._status("getPosition")

    def getEncoder(self, axis, value):  # noqa: N802
        if axis == 6:
            delta = self.target - self.encoder
            self.encoder += max(-self.step, min(self.step, delta))
            value.contents.value = self.encoder
        else:
            value.contents.value = self.axes[axis]
        return self._status("getEncoder", axis)

    def getNumberOfMotors(self):  # noqa: N802
        self.calls.append(("getNumberOfMotors", ()))
        return self.motors

    def unblock(self):
        return self._status("unblock")

    def setCollisionDetection(self, axis, state):  # noqa: N802
        return self._status("setCollisionDetection", axis, state)

    def setPositionCollisionLimit(self, axis, limit):  # noqa: N802
        return self._status("setPositionCollisionLimit", axis, limit)

    def setVelocityCollisionLimit(self, axis, limit):  # noqa: N802
        return self._status("setVelocityCollisionLimit", axis, limit)

    def names(self) -> list[str]:
        """The call names, polls of the gripper encoder and position left out."""
        return [n for n, _ in self.calls if n not in ("getEncoder", "getPosition")]

    def moves(self) -> list[tuple[str, tuple, int, int]]:
        return [(n, *a) for n, a in self.calls if n in ("moveToPos", "moveToPosLin")]


CONNECT = ["initKatana", "getNumberOfMotors", "calibrate"]
GRIPPER_CHECK = ["openGripper", "closeGripper", "openGripper"]


def _config(**changes) -> KatanaConfig:
    return dataclasses.replace(KatanaConfig(), **changes)


def _arm(fake: FakeKNI | None = None, **changes) -> tuple[KatanaArm, FakeKNI]:
    fake = fake or FakeKNI()
    arm = KatanaArm(_config(**changes), DirectKNI(fake), sleep=lambda s: None)
    return arm, fake


def _rotation(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = Rz(phi) Rx(theta) Rz(psi), KNI's Z-X-Z convention."""

    def rz(a):
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    c, s = math.cos(theta), math.sin(theta)
    rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return rz(phi) @ rx @ rz(psi)


# --- frames ------------------------------------------------------------------------------


def test_table_to_arm_known_values_base_at_origin():
    ax, ay, az, phi, theta, psi = table_to_arm(0.1, 0.2, 0.05, 0.0, BasePose())
    assert [ax, ay, az] == pytest.approx([100.0, 200.0, 50.0])
    assert theta == math.pi
    assert phi == pytest.approx(math.atan2(200.0, 100.0) + math.pi / 2)  # the 6M IK's phi
    assert psi == pytest.approx(phi)  # vertical gripper: yaw = phi - psi
    *_, psi_turned = table_to_arm(0.1, 0.2, 0.05, 0.3, BasePose())
    assert psi_turned == pytest.approx(phi - 0.3)


def test_table_to_arm_translates_and_rotates_by_the_base_pose():
    base = BasePose(x=0.1, y=-0.2, z=0.02, yaw=math.pi / 2)  # arm x-axis along table y
    ax, ay, az, phi, _, _ = table_to_arm(0.1, 0.1, 0.07, 0.0, base)
    assert [ax, ay, az] == pytest.approx([300.0, 0.0, 50.0], abs=1e-9)
    assert phi == pytest.approx(math.pi / 2)
    ax, ay, *_ = table_to_arm(0.0, -0.2, 0.02, 0.0, base)  # table -x = arm +y
    assert [ax, ay] == pytest.approx([0.0, 100.0], abs=1e-9)


@pytest.mark.parametrize("pitch", [math.pi, 3.0, 2.0])
def test_euler_angles_point_the_gripper_down_at_the_yaw(pitch):
    base = BasePose(x=0.05, y=-0.3, z=0.01, yaw=0.4)
    for yaw in (-2.5, -0.3, 0.0, 1.0, 3.0):
        ax, ay, _, phi, theta, psi = table_to_arm(0.12, 0.07, 0.1, yaw, base, pitch, 0.2)
        r = _rotation(phi, theta, psi)
        approach = r[:, 2]
        assert approach[2] == pytest.approx(math.cos(pitch))  # pitch pi: straight down
        if pitch != math.pi:  # the 6M tilts only radially, away from the base
            radial = np.array([ax, ay]) / math.hypot(ax, ay)
            assert approach[:2] / np.linalg.norm(approach[:2]) == pytest.approx(radial)
        tool_x = r[:, 0]
        arm_yaw = math.atan2(tool_x[1], tool_x[0])
        want = yaw - 0.2 - base.yaw  # the tool x-axis; the fingers are 0.2 rad on
        assert math.cos(arm_yaw - want) == pytest.approx(1.0)


def test_table_to_arm_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(200):
        base = BasePose(*rng.uniform(-0.3, 0.3, 3), yaw=rng.uniform(-math.pi, math.pi))
        x, y, z = rng.uniform(-0.4, 0.4, 3)
        yaw = rng.uniform(-math.pi, math.pi)
        pitch = rng.uniform(math.pi / 2 + 0.05, math.pi)
        offset = rng.uniform(-1, 1)
        arm = table_to_arm(x, y, z, yaw, base, pitch, offset)
        back = arm_to_table(*arm, base, offset)
        assert back[:3] == pytest.approx((x, y, z), abs=1e-12)
        assert math.remainder(back[3] - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_table_to_arm_rejects_a_horizontal_gripper():
    with pytest.raises(ValueError, match="horizontal"):
        table_to_arm(0.1, 0.1, 0.1, 0.0, BasePose(), pitch=math.pi / 2)


# --- primitives on the fake library ----------------------------------------------------


def test_katana_arm_is_an_arm():
    arm, _ = _arm()
    assert isinstance(arm, Arm)


def test_connect_initialises_calibrates_and_checks_the_gripper():
    arm, fake = _arm(ip_address="10.0.0.7", config_file="/opt/kni/katana6M180.cfg")
    arm.connect()
    assert fake.names() == CONNECT + GRIPPER_CHECK
    assert fake.calls[0] == ("initKatana", (b"/opt/kni/katana6M180.cfg", b"10.0.0.7"))
    assert ("calibrate", (0,)) in fake.calls
    assert fake.encoder == OPEN
    assert arm.position()[:3] == pytest.approx((0.3, 0.0, 0.3))


def test_pick_and_place_sends_the_right_millimetres_and_angles():
    arm, fake = _arm(velocity=80, acceleration=2)
    with arm:
        arm.reach(0.1, 0.2, 0.1, 0.3)
        arm.move_down(0.0125)
        fake.block_at = 20000
        assert arm.grasp() is True
        arm.move_up(0.1)
        arm.reach(-0.05, 0.1, 0.1, -0.4)
        arm.move_down(0.04)
        arm.release()
        arm.move_up(0.1)
        arm.move_out_of_view()
    assert fake.names() == CONNECT + GRIPPER_CHECK + [
        "moveToPos", "moveToPosLin", "closeGripper", "moveToPosLin",
        "moveToPos", "moveToPosLin", "openGripper", "moveToPosLin",
        "moveToPosLin", "moveToPos",
    ]  # fmt: skip
    expected = [
        ("moveToPos", (0.1, 0.2, 0.1, 0.3)),
        ("moveToPosLin", (0.1, 0.2, 0.0125, 0.3)),
        ("moveToPosLin", (0.1, 0.2, 0.1, 0.3)),
        ("moveToPos", (-0.05, 0.1, 0.1, -0.4)),
        ("moveToPosLin", (-0.05, 0.1, 0.04, -0.4)),
        ("moveToPosLin", (-0.05, 0.1, 0.1, -0.4)),
        ("moveToPosLin", (-0.05, 0.1, 0.35, -0.4)),  # up to the park height first
        ("moveToPos", (0.0, -0.35, 0.35, 0.0)),
    ]
    moves = fake.moves()
    assert len(moves) == len(expected)
    for (name, values, velocity, acceleration), (want_name, pose) in zip(
        moves, expected, strict=True
    ):
        assert name == want_name
        assert values == pytest.approx(table_to_arm(*pose, BasePose(), math.pi, 0.0))
        assert (velocity, acceleration) == (80, 2)
    first = moves[0][1]
    assert first[:3] == pytest.approx((100.0, 200.0, 100.0))
    assert first[4] == math.pi
    assert moves[1][1][2] == pytest.approx(12.5)


def test_every_move_reads_the_pose_back():
    arm, fake = _arm()
    arm.connect()
    n = len(fake.calls)
    arm.reach(0.1, 0.2, 0.1, 0.3)
    assert [name for name, _ in fake.calls[n:]] == ["moveToPos", "getPosition"]


def test_primitives_use_the_base_pose():
    base = BasePose(x=0.0, y=-0.4, z=-0.01, yaw=math.pi / 2)
    arm, fake = _arm(base=base)
    arm.connect()
    arm.reach(0.0, 0.0, 0.09, 0.0)
    values = fake.moves()[0][1]
    assert values[:3] == pytest.approx((400.0, 0.0, 100.0), abs=1e-9)


def test_grasp_reports_an_empty_gripper():
    arm, fake = _arm()
    arm.connect()
    arm.reach(0.0, 0.0, 0.05, 0.0)
    assert arm.grasp() is False
    assert fake.encoder == CLOSED


def test_grasp_waits_for_a_slow_start():
    fake = FakeKNI()
    arm, _ = _arm(fake)
    arm.connect()
    arm.reach(0.0, 0.0, 0.05, 0.0)
    fake.step = 0  # the gripper has not started moving yet ...
    polls = []

    def sleep(seconds):
        polls.append(seconds)
        if len(polls) == 2:
            fake.step = 4000  # ... and starts after two polls

    arm._sleep = sleep
    assert arm.grasp() is False


def test_a_gripper_that_never_stops_raises():
    arm, fake = _arm()
    arm.connect()
    fake.step = 100
    arm.config = dataclasses.replace(arm.config, gripper_timeout_s=0.5)
    with pytest.raises(ArmError, match=r"gripper \(axis 6\) was still moving"):
        arm.grasp()


def test_workspace_violation_raises_before_any_call():
    arm, fake = _arm()
    arm.connect()
    arm.reach(0.0, 0.0, 0.1, 0.0)
    before = len(fake.calls)
    with pytest.raises(WorkspaceError, match="outside the workspace"):
        arm.reach(0.5, 0.0, 0.1, 0.0)
    with pytest.raises(WorkspaceError):
        arm.move_down(-0.01)
    assert len(fake.calls) == before


def test_move_down_above_the_gripper_raises():
    arm, fake = _arm()
    arm.connect()
    arm.reach(0.0, 0.0, 0.1, 0.0)
    before = len(fake.calls)
    with pytest.raises(ArmError, match="above the gripper"):
        arm.move_down(0.2)
    with pytest.raises(ArmError, match="below the gripper"):
        arm.move_up(0.05)
    assert len(fake.calls) == before


def test_failed_status_raises_arm_error_naming_the_call():
    arm, fake = _arm()
    arm.connect()
    arm.reach(0.1, 0.2, 0.1, 0.0)
    fake.fail["moveToPosLin"] = -1
    with pytest.raises(ArmError) as err:
        arm.move_down(0.02)
    message = str(err.value)
    assert "KNI moveToPosLin(X=100.000, Y=200.000, Z=20.000" in message
    assert "velocity=50, acceleration=1" in message
    assert "status -1 (ERR_FAILED)" in message
    assert fake.moves()[-1][0] == "moveToPosLin"  # a linear move is not retried
    assert [n for n, *_ in fake.moves()].count("moveToPosLin") == 1
    fake.fail["closeGripper"] = -1
    with pytest.raises(ArmError, match=r"closeGripper\(\) failed with status -1 "):
        arm.grasp()


def test_a_status_the_wrapper_never_returns_is_named_as_such():
    arm, fake = _arm()
    arm.connect()
    fake.fail["openGripper"] = -10
    with pytest.raises(ArmError, match=r"status -10 \(not a kni_wrapper status"):
        arm.release()


def test_failed_init_names_the_address():
    fake = FakeKNI()
    fake.fail["initKatana"] = -1
    arm, _ = _arm(fake, ip_address="192.168.168.232")
    with pytest.raises(ArmError, match=r"initKatana\(configFile='katana6M180.cfg', ipaddress="):
        arm.connect()


def test_too_few_motors_for_the_gripper_axis():
    fake = FakeKNI()
    fake.motors = 5
    arm, _ = _arm(fake)
    with pytest.raises(ArmError, match="gripper_axis=6"):
        arm.connect()
    assert fake.moves() == []


def test_primitives_need_a_connection():
    arm, fake = _arm()
    with pytest.raises(ArmError, match="not connected"):
        arm.reach(0.0, 0.0, 0.1, 0.0)
    with pytest.raises(ArmError, match="not connected"):
        arm.grasp()
    assert fake.calls == []


# --- issue case 2: leaving the adapter never drops the arm -----------------------------


def test_an_error_in_a_with_block_leaves_the_motors_on():
    arm, fake = _arm()
    with pytest.raises(WorkspaceError), arm:
        arm.reach(0.5, 0.0, 0.1, 0.0)
    assert "allMotorsOff" not in fake.names()
    with pytest.raises(ArmError, match="not connected"):
        arm.reach(0.0, 0.0, 0.1, 0.0)  # closed all the same


def test_close_leaves_the_motors_on():
    arm, fake = _arm()
    arm.connect()
    arm.close()
    arm.close()  # idempotent
    assert "allMotorsOff" not in fake.names()


def test_shutdown_parks_then_switches_the_motors_off():
    arm, fake = _arm()
    arm.connect()
    arm.reach(0.1, 0.1, 0.05, 0.0)
    arm.shutdown()
    names = fake.names()
    assert names[-3:] == ["moveToPosLin", "moveToPos", "allMotorsOff"]
    assert fake.moves()[-1][1] == pytest.approx(table_to_arm(0.0, -0.35, 0.35, 0.0, BasePose()))


def test_shutdown_keeps_the_motors_on_when_parking_fails():
    arm, fake = _arm()
    arm.connect()
    arm.reach(0.1, 0.1, 0.05, 0.0)
    fake.fail["moveToPos"] = -1
    fake.refuse_psi = -10.0  # the retry at yaw + pi fails too
    with pytest.raises(ArmError, match="at yaw and at yaw \\+ pi"):
        arm.shutdown()
    assert "allMotorsOff" not in fake.names()


def test_emergency_stop_switches_the_motors_off_at_once():
    arm, fake = _arm()
    arm.connect()
    n = len(fake.moves())
    arm.emergency_stop()
    assert fake.names()[-1] == "allMotorsOff"
    assert len(fake.moves()) == n


# --- issue case 3: honest grasps ---------------------------------------------------------


def test_a_gripper_that_never_moves_is_refused_before_the_first_move():
    fake = FakeKNI()
    fake.gripper_present = False  # `isPresent: NO`: the calls succeed, nothing moves
    arm, _ = _arm(fake)
    with pytest.raises(ArmError, match=r"did not move on closeGripper.*isPresent: NO"):
        arm.connect()
    assert fake.moves() == []


def test_encoders_of_another_katana_are_refused_at_connect():
    fake = FakeKNI()
    fake.open, fake.closed = 31000, -16768  # the Katana 300's .cfg [GRIPPER] values
    arm, _ = _arm(fake)  # the adapter set up with the 6M180's 30770 / 12240
    with pytest.raises(ArmError, match=r"closed to -16768.*gripper_closed_encoder=12240"):
        arm.connect()
    assert fake.moves() == []
    arm, _ = _arm(fake, gripper_open_encoder=31000, gripper_closed_encoder=-16768)
    arm.connect()
    arm.reach(0.0, 0.0, 0.05, 0.0)
    assert arm.grasp() is False  # the empty gripper closes fully: not "held"
    fake.block_at = 5000
    arm.release()
    assert arm.grasp() is True


def test_a_grasp_that_does_not_move_the_fingers_raises():
    arm, fake = _arm()
    arm.connect()
    fake.gripper_present = False  # the gripper stops answering after connect
    with pytest.raises(ArmError, match=r"gripper \(axis 6\) did not close: encoder 30770"):
        arm.grasp()


# --- issue case 5: moves read back, calibration checked, retries, unblock ---------------


def test_a_move_that_reports_success_without_moving_raises():
    arm, fake = _arm()
    fake.pose = table_to_arm(0.0, 0.1, 0.2, 0.0, BasePose())
    arm.connect()
    fake.moving = False
    with pytest.raises(ArmError, match=r"returned success, but the arm reads .* 173\.2 mm off"):
        arm.reach(0.1, 0.2, 0.1, 0.3)
    fake.moving = True
    arm.move_down(0.05)  # the next move starts from the pose read back, not the target
    assert fake.moves()[-1][1][:3] == pytest.approx((0.0, 100.0, 50.0), abs=1e-9)


def test_calibrate_false_needs_encoder_ranges():
    with pytest.raises(ConfigError, match=r"katana\.encoder_ranges=None.*calibrate: false"):
        _config(calibrate=False)


def test_an_uncalibrated_arm_is_refused_before_the_first_move():
    ranges = ((500, 1500), (1500, 2500), (2500, 3500), (3500, 4500), (4500, 5500))
    fake = FakeKNI()
    fake.axes[3] = 0  # axis 3 outside its calibrated range
    arm, _ = _arm(fake, calibrate=False, encoder_ranges=ranges)
    with pytest.raises(ArmError, match=r"axis 3 reads encoder 0, outside .*\[2500, 3500\]"):
        arm.connect()
    assert fake.moves() == []
    assert "openGripper" not in fake.names()
    fake.axes[3] = 3000
    arm, _ = _arm(fake, calibrate=False, encoder_ranges=ranges)
    arm.connect()
    assert fake.names()[:3] == ["initKatana", "getNumberOfMotors", "allMotorsOn"]


def test_a_ptp_move_without_an_ik_solution_is_retried_at_yaw_plus_pi():
    arm, fake = _arm()
    arm.connect()
    *_, psi = table_to_arm(0.1, 0.2, 0.1, 0.3, BasePose())
    fake.refuse_psi = psi - 1e-6  # the wrist cannot reach this psi ...
    arm.reach(0.1, 0.2, 0.1, 0.3)
    (_, first, *_), (_, second, *_) = fake.moves()
    assert first[5] == pytest.approx(psi)
    assert abs(math.remainder(second[5] - first[5], 2 * math.pi)) == pytest.approx(math.pi)
    assert second[:5] == pytest.approx(first[:5])
    *_, yaw = arm.position()  # ... so the fingers' axis is the same, turned by pi
    assert abs(math.remainder(yaw - 0.3, 2 * math.pi)) == pytest.approx(math.pi)
    arm.move_down(0.05)  # the vertical keeps the yaw that was reached
    assert fake.moves()[-1][1][5] == pytest.approx(second[5])


def test_collision_limits_are_set_at_connect_and_unblock_recovers():
    arm, fake = _arm(collision_limits=(300, 200))
    arm.connect()
    limits = [(n, a) for n, a in fake.calls if n.startswith("set")]
    assert ("setPositionCollisionLimit", (1, 300)) in limits
    assert ("setVelocityCollisionLimit", (6, 200)) in limits
    assert ("setCollisionDetection", (1, True)) in limits
    assert len(limits) == 2 * 6 + 1
    arm.unblock()
    assert fake.names()[-1] == "unblock"


# --- configuration -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"velocity": 0}, "katana.velocity=0"),
        ({"velocity": 181}, "katana.velocity=181"),
        ({"acceleration": 3}, "katana.acceleration=3"),
        ({"pitch": 1.0}, "katana.pitch=1.0"),
        ({"ip_address": ""}, "katana.ip_address=''"),
        ({"park": (0.0, 0.0, 0.5, 0.0)}, "katana.park="),
        ({"park": (0.0, 0.0)}, "katana.park="),
        ({"base": BasePose(yaw=math.inf)}, "katana.base.yaw=inf"),
        ({"gripper_axis": 0}, "katana.gripper_axis=0"),
        ({"grasp_margin": 20000}, "katana.grasp_margin=20000"),
        ({"gripper_poll_s": 0}, "katana.gripper_poll_s=0"),
        ({"calibrate": "yes"}, "katana.calibrate='yes'"),
    ],
)
def test_config_validation(changes, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(".", r"\.")):
        _config(**changes)


def test_config_from_a_mapping():
    cfg = from_mapping(
        KatanaConfig,
        {
            "ip_address": "10.0.0.2",
            "base": {"x": 0.0, "y": -0.4, "yaw": 1.5},
            "workspace": {"x": [-0.2, 0.2], "y": [-0.3, 0.2], "z": [0.0, 0.3]},
            "park": [0.0, -0.3, 0.3, 0.0],
        },
        "katana",
    )
    assert cfg.base == BasePose(0.0, -0.4, 0.0, 1.5)
    assert cfg.workspace == Workspace(x=(-0.2, 0.2), y=(-0.3, 0.2), z=(0.0, 0.3))
    assert cfg.park == (0.0, -0.3, 0.3, 0.0)
    with pytest.raises(ConfigError, match=r"katana\.velocty"):
        from_mapping(KatanaConfig, {"velocty": 3}, "katana")
    with pytest.raises(ConfigError, match=r"katana\.base\.roll"):
        from_mapping(KatanaConfig, {"base": {"roll": 1.0}}, "katana")
    with pytest.raises(ConfigError, match=r"workspace\.x=\[1, 0\] is not allowed"):
        from_mapping(KatanaConfig, {"workspace": {"x": [1, 0], "y": [0, 1], "z": [0, 1]}})


# --- the real ctypes path: the stub libkni_wrapper, in this process --------------------


@pytest.fixture(scope="module")
def stub_path(tmp_path_factory):
    return kni_stub.build(tmp_path_factory.mktemp("kni"))


def _hooks(path: str) -> ctypes.CDLL:
    hooks = ctypes.CDLL(path)
    hooks.stub_last_field.argtypes, hooks.stub_last_field.restype = [ctypes.c_int], ctypes.c_double
    for name in ("stub_last_call", "stub_kept_config", "stub_kept_ip"):
        getattr(hooks, name).restype = ctypes.c_char_p
    return hooks


def test_load_kni_sets_the_signatures(stub_path):
    lib = load_kni(stub_path)
    for name, (argtypes, restype) in SIGNATURES.items():
        assert getattr(lib, name).argtypes == argtypes
        assert getattr(lib, name).restype is restype
    assert lib.moveToPos.argtypes[0] is ctypes.POINTER(TPos)
    assert ctypes.sizeof(TPos) == 6 * 8


def test_real_ctypes_marshalling_through_a_stub_library(stub_path):
    hooks = _hooks(stub_path)
    arm = KatanaArm(
        _config(library=stub_path, ip_address="10.1.2.3", velocity=77, acceleration=2),
        DirectKNI(load_kni(stub_path)),
        sleep=lambda s: None,
    )
    arm.connect()
    # KNI keeps the char* it was given: the buffers must outlive the call
    gc.collect()
    junk = [bytes(range(256)) * 4 for _ in range(1000)]
    assert hooks.stub_kept_config() == b"katana6M180.cfg"
    assert hooks.stub_kept_ip() == b"10.1.2.3"
    del junk
    # getPosition filled C's current pose {100, 200, 300, 0.25, 3.0, -0.5} by field name
    assert arm.position() == pytest.approx(arm_to_table(100, 200, 300, 0.25, 3.0, -0.5, BasePose()))

    arm.reach(0.1, -0.05, 0.08, 0.7)
    assert hooks.stub_last_call() == b"getPosition"  # read back after the move
    sent = [hooks.stub_last_field(i) for i in range(6)]
    assert sent == pytest.approx(table_to_arm(0.1, -0.05, 0.08, 0.7, BasePose()))
    assert sent[:3] == pytest.approx((100.0, -50.0, 80.0))
    assert (hooks.stub_last_velocity(), hooks.stub_last_acceleration()) == (77, 2)

    arm.move_down(0.02)
    assert hooks.stub_last_field(2) == pytest.approx(20.0)

    hooks.stub_set_block(20000)  # the fingers stop on a block
    assert arm.grasp() is True
    assert hooks.stub_last_axis() == 6
    hooks.stub_set_block(0)
    arm.release()
    assert arm.gripper_encoder() == OPEN

    hooks.stub_set_status(-1)
    with pytest.raises(ArmError, match=r"moveToPosLin\(.*status -1 \(ERR_FAILED\)"):
        arm.move_up(0.1)
    arm.unblock()
    assert hooks.stub_unblocked() == 1
    arm.close()
    assert hooks.stub_motors_on() == 1  # close() never switches the motors off


def test_load_kni_on_a_missing_path_names_it(tmp_path):
    missing = tmp_path / "no" / "libkni_wrapper.so"
    with pytest.raises(ArmError, match=f"cannot load the KNI library '{missing}'"):
        load_kni(missing)
    with pytest.raises(ArmError, match="cannot load"):
        KatanaArm(_config(library=str(missing)))  # the worker reports it


def test_load_kni_on_a_library_without_the_functions(tmp_path):
    path = kni_stub.compile_c(
        tmp_path, "not_kni", "int initKatana(char *a, char *b) { return 1; }\n"
    )
    with pytest.raises(ArmError, match=r"has no function 'calibrate'"):
        load_kni(path)


def test_load_kni_on_a_library_with_missing_symbols(tmp_path):
    """KNI's own build leaves `lib/linux/kni.so` without the objects it calls into."""
    path = kni_stub.build_partial(tmp_path)
    with pytest.raises(ArmError, match=r"cannot load .*undefined symbol: kni_base_motors"):
        load_kni(path)
