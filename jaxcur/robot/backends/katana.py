"""A Neuronics Katana behind the `Arm` seam, through KNI's C interface in a watched process.

Every KNI call runs in a worker process behind a watchdog (`jaxcur.robot.backends.kni`):
KNI can `exit()` or block forever, and neither may take the play loop with it. A failed,
timed-out or dead call becomes an `ArmError` naming the call; the loop then stops with its
state saved.

Safe stops. Nothing here switches the motors off on an error: an unpowered Katana falls
onto the table. `close()` (and leaving a `with` block, on an error or not) ends the
connection and leaves the motors on, so the arm holds where it is. The motors go off only
in `shutdown()`, after the park pose is reached and read back, or in `emergency_stop()`,
an operator's call.

Honest moves and grasps. Every move reads the pose back (`getPosition`) and raises unless
it lies within `pose_tolerance` of the target (KNI can report success without moving). A
grasp is held only if the gripper encoder moved towards closed and stopped more than
`grasp_margin` short of `gripper_closed_encoder`; a gripper that does not move raises.
`connect()` opens and closes the empty gripper once and refuses an arm whose gripper does
not reach the configured encoders (a missing gripper, `isPresent: NO` in the `.cfg`, makes
KNI's gripper calls succeed without moving), and refuses an uncalibrated arm
(`calibrate: false` with an encoder outside `encoder_ranges`) before the first move.

Frames. KNI coordinates are the arm base frame in millimetres: z up the base axis, x and
y horizontal, z = 0 on the shoulder axis (about 0.20 m above the base plate). `BasePose`
places that frame on the table (metres, yaw about z), so `table_to_arm` is a translation,
a rotation by `-base.yaw` and a scale by 1000.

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
A two-finger gripper is symmetric under yaw + pi, and the wrist can reach some targets
only that way: a PTP move KNI refuses (no IK solution, status -1) is tried once more at
yaw + pi.

One arm per process: the C wrapper keeps its connection in file-static globals (one
worker per `KatanaArm`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable, Mapping
from typing import Any

from jaxcur.core.checks import check_real, fail, is_int, is_real
from jaxcur.robot.backends.kni import (
    KNI,
    KNI_FAILED,
    KNI_SUCCESS,
    SIGNATURES,
    DirectKNI,
    KNIProcess,
    KNITimeouts,
    TPos,
    load_kni,
    status_name,
)
from jaxcur.robot.geometry import BasePose
from jaxcur.robot.seams import DEFAULT_WORKSPACE, ArmError, Workspace

__all__ = [
    "SIGNATURES",
    "BasePose",
    "DirectKNI",
    "KNIProcess",
    "KNITimeouts",
    "KatanaArm",
    "KatanaConfig",
    "TPos",
    "arm_to_table",
    "load_kni",
    "table_to_arm",
]

log = logging.getLogger("katana")


# --- frames ------------------------------------------------------------------------------


def _wrap(angle: float) -> float:
    """The angle in (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def _kni_atan1(x: float, y: float) -> float:
    """KNI_MHF::atan1(x, y): the angle of (x, y) in [0, 2 pi), pi/2 on the y-axis, 0 at
    the origin."""
    if x == 0.0:
        if y == 0.0:
            return 0.0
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
    """How to reach the Katana, how its frame sits on the table, and what it may do.

    `velocity` goes to `moveToPos`/`moveToPosLin`, which pass it to `setMaxVelocity`: the
    velocity limit of every motor (kni_wrapper.h allows 1-180) and also the linear speed
    of linear moves in mm/s (`setMaximumLinearVelocity`, which KNI clamps to 1-300).
    `acceleration` (1 or 2) is passed to `setMaxAccel`, but KNI 4.3's moves ignore it.
    `park` is the out-of-view pose (table x, y, z, yaw); it must lie in `workspace`. The
    gripper encoders are those of the arm's `.cfg` [GRIPPER] section (docs/robot.md lists
    the values shipped with KNI); `connect()` checks the empty gripper reaches them.
    Built from a config file's mapping with
    `jaxcur.config.from_mapping(KatanaConfig, raw, "katana")`.
    """

    library: str = "libkni_wrapper.so"  # see docs/robot.md, "Building KNI"
    config_file: str = "katana6M180.cfg"  # KNI's configfiles450/ or configfiles300/
    ip_address: str = "192.168.1.1"  # the Katana's factory address; port 5566 is fixed
    base: BasePose = dataclasses.field(default_factory=BasePose)
    workspace: Workspace = DEFAULT_WORKSPACE  # the stand-in's box: measure the real one
    park: tuple[float, float, float, float] = (0.0, -0.35, 0.35, 0.0)
    velocity: int = 50
    acceleration: int = 1
    pitch: float = math.pi  # theta of a top-down grasp: pi = straight down
    yaw_offset: float = 0.0  # radians from the tool x-axis to the fingers' closing axis
    calibrate: bool = True  # run KNI's calibration in connect() (needed after power-on)
    # calibrate: false resumes on an arm calibrated since power-on; connect() then checks
    # every axis encoder lies in its (low, high) range (1-based axis order), and refuses
    # the arm otherwise. Required with calibrate: false.
    encoder_ranges: tuple[tuple[int, int], ...] | None = None
    # (position, velocity) collision limits set on every axis at connect, with KNI's
    # collision detection on; None leaves the controller's settings as they are.
    collision_limits: tuple[int, int] | None = None
    pose_tolerance: float = 0.005  # metres between a move's target and the pose read back
    yaw_tolerance: float = 0.05  # radians, the same for the yaw (modulo pi)
    timeouts: KNITimeouts = dataclasses.field(default_factory=KNITimeouts)
    gripper_axis: int = 6  # 1-based; the last motor of a 6M arm
    gripper_open_encoder: int = 30770  # .cfg [GRIPPER]; kni_wrapper.cpp's setGripper's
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
        if not isinstance(self.timeouts, KNITimeouts):
            fail("katana.timeouts", self.timeouts, "expected a KNITimeouts")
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
        self._check_ranges()
        if self.collision_limits is not None and (
            len(self.collision_limits) != 2
            or not all(is_int(v) and v > 0 for v in self.collision_limits)
        ):
            fail(
                "katana.collision_limits",
                self.collision_limits,
                "expected null or [position, velocity]: two integers > 0",
            )
        for key in ("pose_tolerance", "yaw_tolerance"):
            if not is_real(getattr(self, key)) or not getattr(self, key) > 0:
                fail(f"katana.{key}", getattr(self, key), "expected a number > 0")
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
        if not self.gripper_tolerance < self.grasp_margin < span / 2:
            fail(
                "katana.grasp_margin",
                self.grasp_margin,
                f"expected gripper_tolerance={self.gripper_tolerance} < grasp_margin < "
                f"|open - closed| / 2 = {span / 2:g}",
            )
        for key in ("gripper_poll_s", "gripper_timeout_s"):
            if not is_real(getattr(self, key)) or not getattr(self, key) > 0:
                fail(f"katana.{key}", getattr(self, key), "expected a number > 0 (seconds)")
        if not is_real(self.gripper_min_s) or self.gripper_min_s < 0:
            fail("katana.gripper_min_s", self.gripper_min_s, "expected a number >= 0 (seconds)")

    def _check_ranges(self) -> None:
        ranges = self.encoder_ranges
        if ranges is None:
            if not self.calibrate:
                fail(
                    "katana.encoder_ranges",
                    None,
                    "expected one [low, high] encoder range per axis with calibrate: false "
                    "(KNI cannot tell whether the arm was calibrated since power-on, so the "
                    "adapter checks the encoders it reads lie in these ranges)",
                )
            return
        if not all(
            len(pair) == 2 and is_int(pair[0]) and is_int(pair[1]) and pair[0] < pair[1]
            for pair in ranges
        ):
            fail(
                "katana.encoder_ranges",
                ranges,
                "expected a list of [low, high] integer pairs with low < high",
            )
        if len(ranges) < self.gripper_axis - 1:
            fail(
                "katana.encoder_ranges",
                ranges,
                f"expected a range for each of the {self.gripper_axis - 1} arm axes",
            )


# --- the arm ----------------------------------------------------------------------------


def _format_args(args: Mapping[str, Any]) -> str:
    def show(value: Any) -> str:
        return f"{value:.3f}" if isinstance(value, float) else repr(value)

    return ", ".join(f"{k}={show(v)}" for k, v in args.items())


def _yaw_gap(a: float, b: float) -> float:
    """|a - b| modulo pi (the two-finger gripper's symmetry)."""
    return abs(math.remainder(a - b, math.pi))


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
    "stopped"); a block is held when the fingers moved towards closed and stopped more
    than `grasp_margin` counts short of `gripper_closed_encoder`.

    `kni` is what runs the calls: by default a `KNIProcess` (the worker) on
    `config.library`; tests pass a `DirectKNI` on a fake. Use `connect()` and `close()`,
    or a `with` block; neither switches the motors off (see the module docstring).
    """

    def __init__(
        self,
        config: KatanaConfig,
        kni: KNI | None = None,
        *,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.config = config
        self.workspace = config.workspace
        self.kni: KNI = kni if kni is not None else KNIProcess(config.library, config.timeouts)
        self._sleep = sleep
        self._connected = False
        self._pose: tuple[float, float, float, float] | None = None  # table x, y, z, yaw

    # -- connection --

    def connect(self) -> None:
        """initKatana; collision limits; calibrate (or motors on and the encoder check);
        the motor count; the gripper check (open, close empty, open); the pose."""
        cfg = self.config
        self._call(
            "initKatana",
            cfg.config_file,
            cfg.ip_address,
            shown={"configFile": cfg.config_file, "ipaddress": cfg.ip_address},
            require_connection=False,
        )
        self._connected = True
        motors, _ = self.kni.call("getNumberOfMotors")
        if motors < cfg.gripper_axis:
            raise ArmError(
                f"KNI getNumberOfMotors() returned {motors}"
                f"{f' ({status_name(motors)})' if motors < 0 else ''}; "
                f"katana.gripper_axis={cfg.gripper_axis} needs at least that many motors"
            )
        if cfg.collision_limits is not None:
            position, velocity = cfg.collision_limits
            for axis in range(1, motors + 1):
                self._call("setPositionCollisionLimit", axis, position, shown={"axis": axis})
                self._call("setVelocityCollisionLimit", axis, velocity, shown={"axis": axis})
            self._call("setCollisionDetection", 1, True, shown={"state": True})
        if cfg.calibrate:
            self._call("calibrate", 0, shown={"axis": 0})
        else:
            self._call("allMotorsOn")
            self.check_calibrated()
        self.check_gripper()
        self._pose = self.position()

    def check_calibrated(self) -> None:
        """ArmError unless every arm axis encoder lies in `encoder_ranges` (an arm not
        calibrated since power-on reads encoders outside them)."""
        ranges = self.config.encoder_ranges or ()
        for axis, (low, high) in enumerate(ranges[: self.config.gripper_axis - 1], 1):
            value = self.encoder(axis)
            if not low <= value <= high:
                raise ArmError(
                    f"axis {axis} reads encoder {value}, outside katana.encoder_ranges "
                    f"[{low}, {high}]: the arm looks uncalibrated; refusing to move it. "
                    "Run with katana.calibrate=true"
                )

    def check_gripper(self) -> None:
        """Opens, closes (empty) and opens the gripper; ArmError unless it reaches the
        configured open and closed encoders (a missing gripper never moves)."""
        cfg = self.config
        self._call("openGripper")
        opened = self._wait_gripper()
        self._call("closeGripper")
        closed = self._wait_gripper()
        self._call("openGripper")
        reopened = self._wait_gripper()
        if abs(closed - opened) <= cfg.gripper_tolerance:
            raise ArmError(
                f"the gripper (axis {cfg.gripper_axis}) did not move on closeGripper "
                f"(encoder {opened} -> {closed}): no gripper, or `isPresent: NO` in "
                f"{cfg.config_file}'s [GRIPPER] section; refusing to play without one"
            )
        open_, shut = cfg.gripper_open_encoder, cfg.gripper_closed_encoder
        ends = [(opened, open_), (closed, shut), (reopened, open_)]
        if any(abs(read - want) > cfg.grasp_margin for read, want in ends):
            raise ArmError(
                f"the empty gripper opened to {opened}, closed to {closed} and reopened to "
                f"{reopened}, not within grasp_margin={cfg.grasp_margin} of "
                f"katana.gripper_open_encoder={cfg.gripper_open_encoder} and "
                f"gripper_closed_encoder={cfg.gripper_closed_encoder}: set them to "
                f"{cfg.config_file}'s [GRIPPER] values"
            )

    def close(self) -> None:
        """Ends the connection (the worker) and leaves the motors on: the arm holds."""
        if self._connected:
            log.info("Katana disconnected with its motors on: it holds its position")
        self._connected = False
        self._pose = None
        self.kni.close()

    def shutdown(self) -> tuple[float, float, float, float]:
        """Parks the arm (`move_out_of_view`, read back), then switches the motors off and
        closes; returns the park pose read back. If parking fails the motors stay on and
        the ArmError propagates."""
        self.move_out_of_view()
        parked = self.position()
        self._call("allMotorsOff")
        self.close()
        return parked

    def emergency_stop(self) -> None:
        """An operator's call: switches every motor off now, wherever the arm is (it falls
        onto the table), then closes. Use the Katana's own stop if the worker is frozen."""
        try:
            self._call("allMotorsOff")
        finally:
            self.close()

    def unblock(self) -> None:
        """Clears the controllers' collision stop (KNI `unblock`) so the arm moves again;
        the pose is read anew."""
        self._call("unblock")
        self._pose = self.position()

    def __enter__(self) -> KatanaArm:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- queries --

    def position(self) -> tuple[float, float, float, float]:
        """The gripper's current table pose (x, y, z metres, yaw) from getPosition."""
        x, y, z, phi, theta, psi = self._call("getPosition", shown={})
        return arm_to_table(x, y, z, phi, theta, psi, self.config.base, self.config.yaw_offset)

    def encoder(self, axis: int) -> int:
        """The encoder of `axis` (1-based), from getEncoder."""
        return int(self._call("getEncoder", axis, shown={"axis": axis}))

    def gripper_encoder(self) -> int:
        """The gripper axis encoder, from getEncoder."""
        return self.encoder(self.config.gripper_axis)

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
        """closeGripper, wait for the fingers to stop; True if they stopped on a block.

        ArmError if the fingers did not move towards closed (a gripper that does not move
        would otherwise read as holding)."""
        cfg = self.config
        start = self.gripper_encoder()
        self._call("closeGripper")
        stopped = self._wait_gripper()
        towards = (stopped - start) * (cfg.gripper_closed_encoder - cfg.gripper_open_encoder)
        if towards <= 0 or abs(stopped - start) <= cfg.gripper_tolerance:
            raise ArmError(
                f"the gripper (axis {cfg.gripper_axis}) did not close: encoder {start} -> "
                f"{stopped} after closeGripper"
            )
        return abs(stopped - cfg.gripper_closed_encoder) > cfg.grasp_margin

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
    ) -> Any:
        """Runs a KNI call; ArmError naming it and its arguments unless it returns 1."""
        if require_connection:
            self._require_connection()
        status, value = self.kni.call(name, *args)
        if status != KNI_SUCCESS:
            described = _format_args(shown if shown is not None else {})
            raise ArmError(
                f"KNI {name}({described}) failed with status {status} ({status_name(status)})"
            )
        return value

    def _current(self) -> tuple[float, float, float, float]:
        self._require_connection()
        if self._pose is None:
            self._pose = self.position()
        return self._pose

    def _move(self, function: str, x: float, y: float, z: float, yaw: float) -> None:
        """One move, retried once at yaw + pi if a PTP move has no IK solution; then the
        pose is read back and compared with the target."""
        cfg = self.config
        self._require_connection()
        self._pose = None  # unknown if the move fails part-way
        tries = (yaw, _wrap(yaw + math.pi)) if function == "moveToPos" else (yaw,)
        for attempt, target_yaw in enumerate(tries):
            values = table_to_arm(x, y, z, target_yaw, cfg.base, cfg.pitch, cfg.yaw_offset)
            status, _ = self.kni.call(function, list(values), cfg.velocity, cfg.acceleration)
            if status == KNI_SUCCESS:
                break
            shown = dict(zip(("X", "Y", "Z", "phi", "theta", "psi"), values, strict=True))
            shown.update(velocity=cfg.velocity, acceleration=cfg.acceleration)
            if status == KNI_FAILED and attempt + 1 < len(tries):
                log.info("KNI %s(%s) failed; trying yaw + pi", function, _format_args(shown))
                continue
            raise ArmError(
                f"KNI {function}({_format_args(shown)}) failed with status {status} "
                f"({status_name(status)})" + (" at yaw and at yaw + pi" if attempt > 0 else "")
            )
        got = self.position()
        off = math.dist(got[:3], (x, y, z))
        if off > cfg.pose_tolerance or _yaw_gap(got[3], target_yaw) > cfg.yaw_tolerance:
            raise ArmError(
                f"KNI {function} to (x={x:.4f}, y={y:.4f}, z={z:.4f}, yaw={target_yaw:.3f}) "
                f"returned success, but the arm reads (x={got[0]:.4f}, y={got[1]:.4f}, "
                f"z={got[2]:.4f}, yaw={got[3]:.3f}): {1000 * off:.1f} mm off "
                f"(katana.pose_tolerance={cfg.pose_tolerance} m)"
            )
        self._pose = (x, y, z, target_yaw)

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
