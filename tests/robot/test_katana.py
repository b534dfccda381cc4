"""The Katana adapter: frames, primitives against a fake KNI, and real ctypes marshalling."""

from __future__ import annotations

import ctypes
import dataclasses
import math
import shutil
import subprocess
import textwrap

import numpy as np
import pytest

from jaxcur.config import ConfigError, from_mapping
from jaxcur.robot.backends.katana import (
    SIGNATURES,
    BasePose,
    KatanaArm,
    KatanaConfig,
    TPos,
    arm_to_table,
    load_kni,
    table_to_arm,
)
from jaxcur.robot.seams import Arm, ArmError, Workspace, WorkspaceError

OPEN, CLOSED = 30770, 12240


class FakeKNI:
    """The functions of libkni_wrapper with the same names and arguments, in Python.

    Records every call; `fail[name] = code` makes the next call of `name` return `code`.
    The gripper encoder moves `step` counts per `getEncoder` towards its target: closed,
    or `block_at` when a block sits between the fingers.
    """

    def __init__(self, block_at: int | None = 20000, step: int = 4000) -> None:
        self.calls: list[tuple[str, tuple]] = []
        self.fail: dict[str, int] = {}
        self.pose = (300.0, 0.0, 300.0, math.pi / 2, math.pi, 0.0)
        self.encoder = OPEN
        self.target = OPEN
        self.block_at = block_at
        self.step = step
        self.motors = 6

    def _status(self, name: str, *args: object) -> int:
        self.calls.append((name, args))
        return self.fail.pop(name, 1)

    def initKatana(self, config_file, ip_address):  # noqa: N802
        return self._status("initKatana", config_file, ip_address)

    def calibrate(self, axis):
        return self._status("calibrate", axis)

    def allMotorsOn(self):  # noqa: N802
        return self._status("allMotorsOn")

    def allMotorsOff(self):  # noqa: N802
        return self._status("allMotorsOff")

    def openGripper(self):  # noqa: N802
        self.target = OPEN
        return self._status("openGripper")

    def closeGripper(self):  # noqa: N802
        self.target = CLOSED if self.block_at is None else self.block_at
        return self._status("closeGripper")

    def _move(self, name, pos, velocity, acceleration):
        p = pos.contents
        values = (p.X, p.Y, p.Z, p.phi, p.theta, p.psi)
        status = self._status(name, values, velocity, acceleration)
        if status == 1:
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
        delta = self.target - self.encoder
        self.encoder += max(-self.step, min(self.step, delta))
        value.contents.value = self.encoder
        return self._status("getEncoder", axis)

    def getNumberOfMotors(self):  # noqa: N802
        self.calls.append(("getNumberOfMotors", ()))
        return self.motors

    def names(self) -> list[str]:
        """The call names, polls of the gripper encoder and position left out."""
        return [n for n, _ in self.calls if n not in ("getEncoder", "getPosition")]

    def moves(self) -> list[tuple[str, tuple, int, int]]:
        return [(n, *a) for n, a in self.calls if n in ("moveToPos", "moveToPosLin")]


def _config(**changes) -> KatanaConfig:
    return dataclasses.replace(KatanaConfig(), **changes)


def _arm(fake: FakeKNI | None = None, **changes) -> tuple[KatanaArm, FakeKNI]:
    fake = fake or FakeKNI()
    arm = KatanaArm(_config(**changes), lib=fake, sleep=lambda s: None)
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


def test_connect_initialises_calibrates_and_opens():
    arm, fake = _arm(ip_address="10.0.0.7", config_file="/opt/kni/katana6M180.cfg")
    arm.connect()
    assert fake.names() == ["initKatana", "calibrate", "getNumberOfMotors", "openGripper"]
    assert fake.calls[0] == ("initKatana", (b"/opt/kni/katana6M180.cfg", b"10.0.0.7"))
    assert fake.calls[1] == ("calibrate", (0,))
    assert arm.position()[:3] == pytest.approx((0.3, 0.0, 0.3))
    arm.close()
    assert fake.names()[-1] == "allMotorsOff"
    arm.close()  # idempotent
    assert fake.names().count("allMotorsOff") == 1


def test_connect_without_calibration_switches_the_motors_on():
    arm, fake = _arm(calibrate=False)
    arm.connect()
    assert fake.names()[:2] == ["initKatana", "allMotorsOn"]


def test_pick_and_place_sends_the_right_millimetres_and_angles():
    arm, fake = _arm(velocity=80, acceleration=2)
    with arm:
        arm.reach(0.1, 0.2, 0.1, 0.3)
        arm.move_down(0.0125)
        assert arm.grasp() is True
        arm.move_up(0.1)
        arm.reach(-0.05, 0.1, 0.1, -0.4)
        arm.move_down(0.04)
        arm.release()
        arm.move_up(0.1)
        arm.move_out_of_view()
    assert fake.names() == [
        "initKatana", "calibrate", "getNumberOfMotors", "openGripper",
        "moveToPos", "moveToPosLin", "closeGripper", "moveToPosLin",
        "moveToPos", "moveToPosLin", "openGripper", "moveToPosLin",
        "moveToPosLin", "moveToPos", "allMotorsOff",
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


def test_primitives_use_the_base_pose():
    base = BasePose(x=0.0, y=-0.4, z=-0.01, yaw=math.pi / 2)
    arm, fake = _arm(base=base)
    arm.connect()
    arm.reach(0.0, 0.0, 0.09, 0.0)
    values = fake.moves()[0][1]
    assert values[:3] == pytest.approx((400.0, 0.0, 100.0), abs=1e-9)


def test_grasp_reports_an_empty_gripper():
    arm, fake = _arm(FakeKNI(block_at=None))
    arm.connect()
    arm.reach(0.0, 0.0, 0.05, 0.0)
    assert arm.grasp() is False
    assert fake.encoder == CLOSED


def test_grasp_waits_for_a_slow_start():
    fake = FakeKNI(block_at=None)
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
    arm, fake = _arm(FakeKNI(block_at=None, step=100), gripper_timeout_s=0.5)
    fake.encoder = fake.target = OPEN
    arm.connect()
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
    fake.fail["closeGripper"] = -10
    with pytest.raises(ArmError, match=r"closeGripper\(\) failed with status -10 "):
        arm.grasp()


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


def test_primitives_need_a_connection():
    arm, fake = _arm()
    with pytest.raises(ArmError, match="not connected"):
        arm.reach(0.0, 0.0, 0.1, 0.0)
    with pytest.raises(ArmError, match="not connected"):
        arm.grasp()
    assert fake.calls == []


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


# --- the real ctypes path: a stub libkni_wrapper built with gcc ----------------------------

STUB_C = textwrap.dedent(
    r"""
    #include <string.h>
    struct TPos { double X, Y, Z; double phi, theta, psi; };

    static int next_status = 1, last_velocity, last_acceleration, last_axis, encoder = 20000;
    static char last_call[32], last_config[256], last_ip[64];
    static struct TPos last_pos, current = {100.0, 200.0, 300.0, 0.25, 3.0, -0.5};

    static int done(const char *name) {
        int status = next_status;
        strncpy(last_call, name, sizeof last_call - 1);
        next_status = 1;
        return status;
    }
    int initKatana(char *configFile, char *ipaddress) {
        strncpy(last_config, configFile, sizeof last_config - 1);
        strncpy(last_ip, ipaddress, sizeof last_ip - 1);
        return done("initKatana");
    }
    int calibrate(int axis) { last_axis = axis; return done("calibrate"); }
    int allMotorsOn(void) { return done("allMotorsOn"); }
    int allMotorsOff(void) { return done("allMotorsOff"); }
    int openGripper(void) { return done("openGripper"); }
    int closeGripper(void) { return done("closeGripper"); }
    static int move(const char *name, struct TPos *pos, int velocity, int acceleration) {
        last_pos = *pos; current = *pos;
        last_velocity = velocity; last_acceleration = acceleration;
        return done(name);
    }
    int moveToPos(struct TPos *pos, int velocity, int acceleration) {
        return move("moveToPos", pos, velocity, acceleration);
    }
    int moveToPosLin(struct TPos *targetPos, int velocity, int acceleration) {
        return move("moveToPosLin", targetPos, velocity, acceleration);
    }
    int getPosition(struct TPos *pos) { *pos = current; return done("getPosition"); }
    int getEncoder(int axis, int *value) {
        last_axis = axis; *value = encoder;
        return done("getEncoder");
    }
    int getNumberOfMotors(void) { return 6; }

    /* test hooks, read through C's own field names */
    void stub_set_status(int status) { next_status = status; }
    void stub_set_encoder(int value) { encoder = value; }
    double stub_last_field(int i) {
        switch (i) {
            case 0: return last_pos.X;
            case 1: return last_pos.Y;
            case 2: return last_pos.Z;
            case 3: return last_pos.phi;
            case 4: return last_pos.theta;
            default: return last_pos.psi;
        }
    }
    int stub_last_velocity(void) { return last_velocity; }
    int stub_last_acceleration(void) { return last_acceleration; }
    int stub_last_axis(void) { return last_axis; }
    const char *stub_last_call(void) { return last_call; }
    const char *stub_last_config(void) { return last_config; }
    const char *stub_last_ip(void) { return last_ip; }
    """
)


def _compile(directory, name: str, source: str) -> str:
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.fail("gcc is needed to build the stub KNI library for the ctypes test")
    c_file, so_file = directory / f"{name}.c", directory / f"lib{name}.so"
    c_file.write_text(source)
    subprocess.run(
        [gcc, "-shared", "-fPIC", "-O0", "-Wall", "-o", str(so_file), str(c_file)],
        check=True,
        capture_output=True,
    )
    return str(so_file)


@pytest.fixture(scope="module")
def stub_path(tmp_path_factory):
    return _compile(tmp_path_factory.mktemp("kni"), "kni_stub", STUB_C)


def _hooks(path: str) -> ctypes.CDLL:
    hooks = ctypes.CDLL(path)
    hooks.stub_last_field.argtypes, hooks.stub_last_field.restype = [ctypes.c_int], ctypes.c_double
    for name in ("stub_last_call", "stub_last_config", "stub_last_ip"):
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
        sleep=lambda s: None,
    )  # lib=None: loaded through load_kni
    arm.connect()
    assert hooks.stub_last_config() == b"katana6M180.cfg"
    assert hooks.stub_last_ip() == b"10.1.2.3"
    # getPosition filled C's current pose {100, 200, 300, 0.25, 3.0, -0.5} by field name
    assert arm.position() == pytest.approx(arm_to_table(100, 200, 300, 0.25, 3.0, -0.5, BasePose()))

    arm.reach(0.1, -0.05, 0.08, 0.7)
    assert hooks.stub_last_call() == b"moveToPos"
    sent = [hooks.stub_last_field(i) for i in range(6)]
    assert sent == pytest.approx(table_to_arm(0.1, -0.05, 0.08, 0.7, BasePose()))
    assert sent[:3] == pytest.approx((100.0, -50.0, 80.0))
    assert (hooks.stub_last_velocity(), hooks.stub_last_acceleration()) == (77, 2)

    arm.move_down(0.02)
    assert hooks.stub_last_call() == b"moveToPosLin"
    assert hooks.stub_last_field(2) == pytest.approx(20.0)

    hooks.stub_set_encoder(20000)  # the fingers stopped on a block
    assert arm.grasp() is True
    assert hooks.stub_last_axis() == 6
    hooks.stub_set_encoder(CLOSED)
    assert arm.gripper_encoder() == CLOSED

    hooks.stub_set_status(-3)
    with pytest.raises(ArmError, match=r"moveToPosLin\(.*status -3 \(ERR_STATE_MISMATCH\)"):
        arm.move_up(0.1)
    arm.close()
    assert hooks.stub_last_call() == b"allMotorsOff"


def test_load_kni_on_a_missing_path_names_it(tmp_path):
    missing = tmp_path / "no" / "libkni_wrapper.so"
    with pytest.raises(ArmError, match=f"cannot load the KNI library '{missing}'"):
        load_kni(missing)
    with pytest.raises(ArmError, match="cannot load"):
        KatanaArm(_config(library=str(missing)))


def test_load_kni_on_a_library_without_the_functions(tmp_path):
    path = _compile(tmp_path, "not_kni", "int initKatana(char *a, char *b) { return 1; }\n")
    with pytest.raises(ArmError, match=r"has no function 'calibrate'"):
        load_kni(path)
