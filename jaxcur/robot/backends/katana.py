"""A Neuronics Katana behind the `Arm` seam, through KNI's C interface (ctypes).

KNI (Katana Native Interface, Neuronics AG) ships a C wrapper, `libkni_wrapper.so`, declared
in `include/kni_wrapper/kni_wrapper.h` and implemented in `src/kni_wrapper/kni_wrapper.cpp`
(KNI 4.3.0; a copy is vendored in the ROS driver uos/katana_driver under `kni/KNI_4.3.0/`).
The signatures bound by `load_kni`, as declared there::

    struct TPos { double X, Y, Z; double phi, theta, psi; };   // mm and radians
    int initKatana(char* configFile, char* ipaddress);  // TCP, port fixed to 5566 inside
    int calibrate(int axis);                  // axis is ignored: calibrates every axis
    int allMotorsOn(void);  int allMotorsOff(void);
    int openGripper(void);  int closeGripper(void);   // start the move, do not wait
    int moveToPos(struct TPos* pos, int velocity, int acceleration);        // PTP, IK
    int moveToPosLin(struct TPos* targetPos, int velocity, int acceleration);  // linear
    int getPosition(struct TPos* pos);
    int getEncoder(int axis, int& value);     // C++ reference: a pointer in the C ABI
    int getNumberOfMotors(void);              // the count, or -1 on failure

Return convention (header comments "returns -1 on failure, 1 if successful"; the .cpp
returns `ERR_SUCCESS` from the header's enum `{ERR_NONE = 0, ERR_SUCCESS = 1}` and
`ERR_FAILED` on a caught exception): success is exactly 1. The negative codes are KNI's
`cdlCOMExceptions.h` enum, `ERR_FAILED = -1` to `ERR_PERIPHERAL = -13`
(`STATUS_NAMES`). Every status other than 1 raises `ArmError` naming the call.

Frames. KNI coordinates are the arm base frame in millimetres: z up the base axis, x and
y horizontal. `BasePose` places that frame on the table (metres, yaw about z), so
`table_to_arm` is a translation, a rotation by `-base.yaw` and a scale by 1000.

Orientation. KNI uses Z-X-Z Euler angles, R = Rz(phi) Rx(theta) Rz(psi) (in
`KatanaKinematics6M180::DK`: phi = atan2(R13, -R23), theta = acos(R33),
psi = atan2(R31, R32)). theta is the gripper's pitch from the vertical: 0 points the
gripper up, pi points it straight down (a top-down grasp). The 5-DOF Katana 6M cannot
choose phi: its IK overwrites it with `atan1(X, Y) + pi/2` (the base rotation plus 90°),
so `table_to_arm` sends that same phi and puts the yaw into psi (the wrist roll,
theta5 = -psi). The horizontal direction of the tool x-axis is
`phi + atan2(cos(theta) sin(psi), cos(psi))`, which for theta = pi is `phi - psi`; the
gripper yaw in table coordinates is that direction plus `base.yaw` plus `yaw_offset`
(a calibration constant: the angle of the fingers' closing axis from the tool x-axis).
A two-finger gripper is symmetric under yaw + pi; KNI raises (status -1) when the wrist
cannot reach psi, so a caller may pass yaw modulo pi.

One arm per process: the C wrapper keeps its connection in file-static globals.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
import os
import time
from collections.abc import Callable, Mapping
from typing import Any, Protocol

from jaxcur.config import check_real, fail, is_int, is_real
from jaxcur.robot.seams import DEFAULT_WORKSPACE, ArmError, Workspace

KNI_SUCCESS = 1  # kni_wrapper.h: enum {ERR_NONE = 0, ERR_SUCCESS = 1}
STATUS_NAMES = {  # kni_wrapper.h and KNI/cdlCOMExceptions.h
    1: "ERR_SUCCESS",
    0: "ERR_NONE",
    -1: "ERR_FAILED",
    -2: "ERR_INVALID_ARGUMENT",
    -3: "ERR_STATE_MISMATCH",
    -4: "ERR_TYPE_MISMATCH",
    -5: "ERR_RANGE_MISMATCH",
    -6: "ERR_AXIS_HEARTBEAT",
    -7: "ERR_AXIS_OPERATIONAL",
    -8: "ERR_AXIS_MOVE",
    -9: "ERR_AXIS_MOVE_POLY",
    -10: "ERR_AXIS_COLLISION",
    -11: "ERR_AXIS_ANY",
    -12: "ERR_CRC",
    -13: "ERR_PERIPHERAL",
}


class TPos(ctypes.Structure):
    """kni_wrapper.h `struct TPos`: position in mm, Z-X-Z Euler angles in radians."""

    _fields_ = [
        ("X", ctypes.c_double),
        ("Y", ctypes.c_double),
        ("Z", ctypes.c_double),
        ("phi", ctypes.c_double),
        ("theta", ctypes.c_double),
        ("psi", ctypes.c_double),
    ]


_POS = ctypes.POINTER(TPos)
_INT = ctypes.c_int
SIGNATURES: dict[str, tuple[list[Any], Any]] = {  # name: (argtypes, restype)
    "initKatana": ([ctypes.c_char_p, ctypes.c_char_p], _INT),
    "calibrate": ([_INT], _INT),
    "allMotorsOn": ([], _INT),
    "allMotorsOff": ([], _INT),
    "openGripper": ([], _INT),
    "closeGripper": ([], _INT),
    "moveToPos": ([_POS, _INT, _INT], _INT),
    "moveToPosLin": ([_POS, _INT, _INT], _INT),
    "getPosition": ([_POS], _INT),
    "getEncoder": ([_INT, ctypes.POINTER(_INT)], _INT),
    "getNumberOfMotors": ([], _INT),
}


class KNILibrary(Protocol):
    """The subset of `libkni_wrapper.so` that `KatanaArm` calls (see `SIGNATURES`)."""

    def initKatana(self, config_file: bytes, ip_address: bytes) -> int: ...  # noqa: N802
    def calibrate(self, axis: int) -> int: ...
    def allMotorsOn(self) -> int: ...  # noqa: N802
    def allMotorsOff(self) -> int: ...  # noqa: N802
    def openGripper(self) -> int: ...  # noqa: N802
    def closeGripper(self) -> int: ...  # noqa: N802
    def moveToPos(self, pos: Any, velocity: int, acceleration: int) -> int: ...  # noqa: N802
    def moveToPosLin(self, pos: Any, velocity: int, acceleration: int) -> int: ...  # noqa: N802
    def getPosition(self, pos: Any) -> int: ...  # noqa: N802
    def getEncoder(self, axis: int, value: Any) -> int: ...  # noqa: N802
    def getNumberOfMotors(self) -> int: ...  # noqa: N802


def load_kni(path: str | os.PathLike[str]) -> ctypes.CDLL:
    """Loads the KNI C wrapper and sets argtypes/restype of every function `KatanaArm` uses.

    `path` is a file path, or a bare name looked up like `dlopen` does (LD_LIBRARY_PATH).
    Raises `ArmError` naming the path if the library cannot be loaded or lacks a function.
    """
    try:
        lib = ctypes.CDLL(os.fspath(path))
    except OSError as err:
        raise ArmError(f"cannot load the KNI library {os.fspath(path)!r}: {err}") from err
    for name, (argtypes, restype) in SIGNATURES.items():
        try:
            function = getattr(lib, name)
        except AttributeError as err:
            raise ArmError(
                f"the KNI library {os.fspath(path)!r} has no function {name!r}: "
                "expected Neuronics' libkni_wrapper (kni_wrapper.h)"
            ) from err
        function.argtypes = argtypes
        function.restype = restype
    return lib


# --- frames ------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class BasePose:
    """Where the KNI base frame sits on the table: origin in metres, yaw in radians.

    `yaw` is the angle of the arm's x-axis from the table's x-axis, counter-clockwise
    seen from above; `z` is the height of the KNI origin above the table surface.
    """

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0


def _wrap(angle: float) -> float:
    """The angle in (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def _kni_atan1(x: float, y: float) -> float:
    """KNI_MHF::atan1(x, y): the angle of (x, y) in [0, 2 pi), pi/2 on the y-axis."""
    if x == 0.0:
        return math.pi / 2.0 + (math.pi if y < 0.0 else 0.0)
    angle = math.atan(y / x)
    if x < 0.0:
        return angle + math.pi
    if y < 0.0:
        return angle + 2.0 * math.pi
    return angle


def table_to_arm(
    x: float,
    y: float,
    z: float,
    yaw: float,
    base: BasePose,
    pitch: float = math.pi,
    yaw_offset: float = 0.0,
) -> tuple[float, float, float, float, float, float]:
    """A table pose (metres, gripper yaw) -> KNI `TPos` values (X, Y, Z mm, phi, theta, psi).

    theta = `pitch` (pi: straight down); phi is what the Katana 6M IK imposes,
    `atan1(X, Y) + pi/2`; psi turns the tool x-axis to table yaw `yaw - yaw_offset`, so
    the fingers' closing axis (`yaw_offset` from the tool x-axis) lies at `yaw`.
    Requires cos(pitch) != 0 (the gripper not horizontal). Angles come back in (-pi, pi].
    """
    if abs(math.cos(pitch)) < 1e-9:
        raise ValueError(f"pitch={pitch!r}: the gripper is horizontal, so yaw is undefined")
    dx, dy, dz = x - base.x, y - base.y, z - base.z
    c, s = math.cos(base.yaw), math.sin(base.yaw)
    arm_x = 1000.0 * (c * dx + s * dy)
    arm_y = 1000.0 * (-s * dx + c * dy)
    arm_z = 1000.0 * dz
    phi = _wrap(_kni_atan1(arm_x, arm_y) + math.pi / 2.0)
    delta = (yaw - yaw_offset - base.yaw) - phi  # wanted: atan2(cos θ sin ψ, cos ψ) = delta
    psi = _wrap(math.atan2(math.sin(delta) / math.cos(pitch), math.cos(delta)))
    return arm_x, arm_y, arm_z, phi, pitch, psi


def arm_to_table(
    arm_x: float,
    arm_y: float,
    arm_z: float,
    phi: float,
    theta: float,
    psi: float,
    base: BasePose,
    yaw_offset: float = 0.0,
) -> tuple[float, float, float, float]:
    """The inverse of `table_to_arm`: KNI `TPos` values -> table (x, y, z metres, yaw)."""
    c, s = math.cos(base.yaw), math.sin(base.yaw)
    x = base.x + (c * arm_x - s * arm_y) / 1000.0
    y = base.y + (s * arm_x + c * arm_y) / 1000.0
    z = base.z + arm_z / 1000.0
    tool_yaw = phi + math.atan2(math.cos(theta) * math.sin(psi), math.cos(psi))
    return x, y, z, _wrap(tool_yaw + base.yaw + yaw_offset)


# --- configuration ---------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class KatanaConfig:
    """How to reach the Katana and how its frame sits on the table.

    velocity and acceleration go to `moveToPos`/`moveToPosLin`, which pass them to
    `setMaxVelocity`/`setMaxAccel` for every axis (velocity also caps linear moves);
    kni_wrapper.h allows velocity 1-180 and acceleration 1 or 2. `park` is the out-of-view
    pose (table x, y, z, yaw); it must lie in `workspace`. The gripper encoders are those
    of the .cfg file's [GRIPPER] section (the defaults are the values kni_wrapper.cpp's
    `setGripper` hard-codes). Built from a config file's mapping with
    `jaxcur.config.from_mapping(KatanaConfig, raw, "katana")`.
    """

    library: str = "libkni_wrapper.so"
    config_file: str = "katana6M180.cfg"  # KNI's configfiles450/ or configfiles300/
    ip_address: str = "192.168.1.1"  # the Katana's factory address; port 5566 is fixed
    base: BasePose = BasePose()
    workspace: Workspace = DEFAULT_WORKSPACE  # the stand-in's box: measure the real one
    park: tuple[float, float, float, float] = (0.0, -0.35, 0.35, 0.0)
    velocity: int = 50
    acceleration: int = 1
    pitch: float = math.pi  # theta of a top-down grasp: pi = straight down
    yaw_offset: float = 0.0  # radians from the tool x-axis to the fingers' closing axis
    calibrate: bool = True  # run KNI's calibration in connect() (needed after power-on)
    gripper_axis: int = 6  # 1-based; the last motor of a 6M arm
    gripper_open_encoder: int = 30770
    gripper_closed_encoder: int = 12240
    grasp_margin: int = 500  # encoder counts short of closed that mean "a block is held"
    gripper_tolerance: int = 20  # counts between polls that count as "not moving"
    gripper_poll_s: float = 0.1
    gripper_min_s: float = 0.5  # wait at least this long for the gripper to start moving
    gripper_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        for key in ("library", "config_file", "ip_address"):
            value = getattr(self, key)
            if not isinstance(value, str) or not value:
                fail(f"katana.{key}", value, "expected a non-empty string")
        if not isinstance(self.base, BasePose):
            fail(
                "katana.base", self.base, "expected a BasePose (x, y, z in metres, yaw in radians)"
            )
        for key in ("x", "y", "z", "yaw"):
            check_real(f"katana.base.{key}", getattr(self.base, key))
        if not isinstance(self.workspace, Workspace):
            fail("katana.workspace", self.workspace, "expected a Workspace")
        if len(self.park) != 4 or not all(is_real(v) for v in self.park):
            fail("katana.park", self.park, "expected 4 finite numbers (x, y, z metres, yaw)")
        if not self.workspace.contains(*self.park[:3]):
            fail(
                "katana.park", self.park, f"expected a point inside the workspace {self.workspace}"
            )
        if not is_int(self.velocity) or not 1 <= self.velocity <= 180:
            fail(
                "katana.velocity", self.velocity, "expected an integer in [1, 180] (kni_wrapper.h)"
            )
        if self.acceleration not in (1, 2) or isinstance(self.acceleration, bool):
            fail("katana.acceleration", self.acceleration, "expected 1 or 2 (kni_wrapper.h)")
        if not is_real(self.pitch) or not math.pi / 2 < self.pitch <= math.pi:
            fail(
                "katana.pitch",
                self.pitch,
                "expected radians in (pi/2, pi]: the gripper points down",
            )
        if not is_real(self.yaw_offset):
            fail("katana.yaw_offset", self.yaw_offset, "expected a finite number (radians)")
        if not isinstance(self.calibrate, bool):
            fail("katana.calibrate", self.calibrate, "expected true or false")
        if not is_int(self.gripper_axis) or self.gripper_axis < 1:
            fail(
                "katana.gripper_axis", self.gripper_axis, "expected an integer >= 1 (1-based axis)"
            )
        for key in ("gripper_open_encoder", "gripper_closed_encoder"):
            if not is_int(getattr(self, key)):
                fail(f"katana.{key}", getattr(self, key), "expected an integer (encoder counts)")
        if self.gripper_open_encoder == self.gripper_closed_encoder:
            fail("katana.gripper_closed_encoder", self.gripper_closed_encoder, "expected != open")
        for key in ("grasp_margin", "gripper_tolerance"):
            if not is_int(getattr(self, key)) or getattr(self, key) < 0:
                fail(
                    f"katana.{key}", getattr(self, key), "expected an integer >= 0 (encoder counts)"
                )
        span = abs(self.gripper_open_encoder - self.gripper_closed_encoder)
        if self.grasp_margin >= span:
            fail("katana.grasp_margin", self.grasp_margin, f"expected < |open - closed| = {span}")
        for key in ("gripper_poll_s", "gripper_timeout_s"):
            if not is_real(getattr(self, key)) or not getattr(self, key) > 0:
                fail(f"katana.{key}", getattr(self, key), "expected a number > 0 (seconds)")
        if not is_real(self.gripper_min_s) or self.gripper_min_s < 0:
            fail("katana.gripper_min_s", self.gripper_min_s, "expected a number >= 0 (seconds)")


# --- the arm ----------------------------------------------------------------------------


def _status_name(code: int) -> str:
    return STATUS_NAMES.get(code, "unknown status")


def _format_args(args: Mapping[str, Any]) -> str:
    def show(value: Any) -> str:
        return f"{value:.3f}" if isinstance(value, float) else repr(value)

    return ", ".join(f"{k}={show(v)}" for k, v in args.items())


class KatanaArm:
    """The `Arm` seam on a Katana through KNI: PTP moves above the table, linear verticals.

    `reach` and `move_out_of_view` are point-to-point IK moves (`moveToPos`); `move_down`
    and `move_up` are straight lines (`moveToPosLin`) at the last reached x, y and yaw.
    KNI's moves block until reached; its gripper commands do not, so `grasp` and
    `release` poll the gripper encoder until it stops.

    `grasp` heuristic (the C wrapper has no finger contact sensor, and its `getForce`
    reads only current-controlled axes, so it is not used): after `closeGripper` the
    gripper axis encoder is polled until it changes by at most `gripper_tolerance`
    between polls (and `gripper_min_s` has passed, so a slow start is not read as
    "stopped"); a block is held when it stopped more than `grasp_margin` counts short of
    `gripper_closed_encoder`, i.e. something kept the fingers apart.

    `lib` is the loaded library or any object with the same functions (tests pass a
    fake); by default `load_kni(config.library)`. Use `connect()`/`close()` or a `with`.
    """

    def __init__(
        self,
        config: KatanaConfig,
        lib: KNILibrary | None = None,
        *,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.config = config
        self.workspace = config.workspace
        self.lib = lib if lib is not None else load_kni(config.library)
        self._sleep = sleep
        self._connected = False
        self._pose: tuple[float, float, float, float] | None = None  # table x, y, z, yaw

    # -- connection --

    def connect(self) -> None:
        """initKatana (+ calibrate, or allMotorsOn), check the gripper axis, open the gripper."""
        cfg = self.config
        self._call(
            "initKatana",
            os.fsencode(cfg.config_file),
            cfg.ip_address.encode(),
            shown={"configFile": cfg.config_file, "ipaddress": cfg.ip_address},
            require_connection=False,
        )
        self._connected = True
        if cfg.calibrate:
            self._call("calibrate", 0, shown={"axis": 0})
        else:
            self._call("allMotorsOn")
        motors = int(self.lib.getNumberOfMotors())
        if motors < cfg.gripper_axis:
            raise ArmError(
                f"KNI getNumberOfMotors() returned {motors}"
                f"{f' ({_status_name(motors)})' if motors < 0 else ''}; "
                f"katana.gripper_axis={cfg.gripper_axis} needs at least that many motors"
            )
        self._call("openGripper")
        self._wait_gripper()
        self._pose = self.position()

    def close(self) -> None:
        """allMotorsOff. The arm then goes limp: park it (move_out_of_view) before."""
        if self._connected:
            self._connected = False
            self._pose = None
            self._call("allMotorsOff", require_connection=False)

    def __enter__(self) -> KatanaArm:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- queries --

    def position(self) -> tuple[float, float, float, float]:
        """The gripper's current table pose (x, y, z metres, yaw) from getPosition."""
        pos = TPos()
        self._call("getPosition", ctypes.pointer(pos), shown={})
        return arm_to_table(
            pos.X, pos.Y, pos.Z, pos.phi, pos.theta, pos.psi, self.config.base,
            self.config.yaw_offset,
        )  # fmt: skip

    def gripper_encoder(self) -> int:
        """The gripper axis encoder, from getEncoder."""
        value = ctypes.c_int(0)
        axis = self.config.gripper_axis
        self._call("getEncoder", axis, ctypes.pointer(value), shown={"axis": axis})
        return int(value.value)

    # -- the Arm primitives --

    def reach(self, x: float, y: float, z: float, yaw: float) -> None:
        """PTP move of the gripper (held block or not) to hover at (x, y, z) with `yaw`."""
        self.workspace.check(x, y, z)
        self._move("moveToPos", x, y, z, yaw)

    def move_down(self, z: float) -> None:
        """Linear move straight down to height z at the current x, y and yaw."""
        x, y, z0, yaw = self._current()
        if z > z0 + 1e-6:
            raise ArmError(f"move_down(z={z:.4f}) is above the gripper (z={z0:.4f})")
        self.workspace.check(x, y, z)
        self._move("moveToPosLin", x, y, z, yaw)

    def move_up(self, z: float) -> None:
        """Linear move straight up to height z at the current x, y and yaw."""
        x, y, z0, yaw = self._current()
        if z < z0 - 1e-6:
            raise ArmError(f"move_up(z={z:.4f}) is below the gripper (z={z0:.4f})")
        self.workspace.check(x, y, z)
        self._move("moveToPosLin", x, y, z, yaw)

    def grasp(self) -> bool:
        """closeGripper, wait for the fingers to stop; True if they stopped on a block."""
        self._call("closeGripper")
        stopped = self._wait_gripper()
        return abs(stopped - self.config.gripper_closed_encoder) > self.config.grasp_margin

    def release(self) -> None:
        """openGripper and wait until the fingers have stopped opening."""
        self._call("openGripper")
        self._wait_gripper()

    def move_out_of_view(self) -> None:
        """Up to the park height (linear), then PTP to `config.park`."""
        px, py, pz, pyaw = self.config.park
        self.workspace.check(px, py, pz)
        x, y, z, yaw = self._current()
        if z < pz:
            self.workspace.check(x, y, pz)
            self._move("moveToPosLin", x, y, pz, yaw)
        self._move("moveToPos", px, py, pz, pyaw)

    # -- internals --

    def _require_connection(self) -> None:
        if not self._connected:
            raise ArmError("the Katana is not connected: call connect() (or use `with`)")

    def _call(
        self,
        name: str,
        *args: Any,
        shown: Mapping[str, Any] | None = None,
        require_connection: bool = True,
    ) -> None:
        if require_connection:
            self._require_connection()
        status = int(getattr(self.lib, name)(*args))
        if status != KNI_SUCCESS:
            described = _format_args(shown if shown is not None else {})
            raise ArmError(
                f"KNI {name}({described}) failed with status {status} ({_status_name(status)})"
            )

    def _current(self) -> tuple[float, float, float, float]:
        self._require_connection()
        if self._pose is None:
            self._pose = self.position()
        return self._pose

    def _move(self, function: str, x: float, y: float, z: float, yaw: float) -> None:
        cfg = self.config
        self._require_connection()
        values = table_to_arm(x, y, z, yaw, cfg.base, cfg.pitch, cfg.yaw_offset)
        pos = TPos(*values)
        shown = dict(zip(("X", "Y", "Z", "phi", "theta", "psi"), values, strict=True))
        shown.update(velocity=cfg.velocity, acceleration=cfg.acceleration)
        self._pose = None  # unknown if the move fails part-way
        self._call(function, ctypes.pointer(pos), cfg.velocity, cfg.acceleration, shown=shown)
        self._pose = (x, y, z, yaw)

    def _wait_gripper(self) -> int:
        """Polls the gripper encoder until it stops moving; returns where it stopped."""
        cfg = self.config
        min_polls = math.ceil(cfg.gripper_min_s / cfg.gripper_poll_s)
        max_polls = max(math.ceil(cfg.gripper_timeout_s / cfg.gripper_poll_s), min_polls + 1)
        start = previous = self.gripper_encoder()
        for poll in range(1, max_polls + 1):
            self._sleep(cfg.gripper_poll_s)
            current = self.gripper_encoder()
            still = abs(current - previous) <= cfg.gripper_tolerance
            moved = abs(current - start) > cfg.gripper_tolerance
            if still and (moved or poll >= min_polls):
                return current
            previous = current
        raise ArmError(
            f"the gripper (axis {cfg.gripper_axis}) was still moving after "
            f"{cfg.gripper_timeout_s} s (encoder {previous})"
        )
