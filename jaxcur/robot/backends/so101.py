"""An SO-101 arm (TheRobotStudio / Hugging Face: six Feetech STS3215 servos on one serial
bus) behind the `Arm` seam, through `feetech.FeetechBus`.

Frames. The arm's base frame is `kinematics.so101`'s (the published model's base: z up,
x forward at zero pan, origin on the base plate). `BasePose` places it on the table, so
`table_to_arm` is a translation and a rotation by `-base.yaw`, and a table yaw is the arm's
yaw plus `base.yaw`. Straight down, the SO-101 reaches nothing more than about 0.09 m above
its base plate, and play travels at 0.12 m: the arm stands on a riser (`base.z`), so that
table heights from the floor to the travel height fall in its reach (docs/robot.md).

Moves. Every primitive is a straight line in table space from the gripper's pose, cut into
waypoints at most `path_step` apart. Each waypoint is solved by `so101.inverse` (a top-down
grasp, the solution nearest the previous waypoint's) within the joint limits of the model
and of the calibration file both (`joint_limits`), all before anything moves: a target out
of reach is a `WorkspaceError`, and no goal is sent. A waypoint's goals go out in one SYNC
WRITE, after one of their Goal_Velocity; then Present_Position is polled until every joint
is within `tolerance` ticks of its goal. Each STS3215 runs to its goal at its own
Goal_Velocity, none waiting for the others, so each joint's is in proportion to how far it
turns (`speed` for the farthest): the joints arrive together, along a straight line in
joint space, which between close waypoints keeps the fingers near the line in table space.
(At one speed for all, the joints that turn least arrive first, and a 2 cm descent bowed
8-26 mm off its line on the simulated rig.) `reach` goes up to the higher of its start and its
target, across, then down, so it never moves sideways below both. The first move after
`connect`, from a pose that is not top-down inside the workspace (the arm folded at rest),
is one joint-space move to its target: start with the arm above the play area, where the
dry run parks it.

Grasps. The gripper closes towards `gripper_closed` and is watched until it stops: at its
goal (closed on nothing), or short of it, standing still for `gripper_settle_s` (on a
block). It holds a block if it stopped more than `grasp_margin` short of closed; it then
holds `gripper_squeeze` past where it stopped rather than pushing on at full torque to
closed. The judgment is made from positions alone: the fake bus reads Moving from the
velocity, and whether a real STS3215 clears Moving when blocked short of its goal is not
documented. The gripper's overload flag, which a gripper stalled on a block may raise, is
tolerated while the gripper moves; any other flag is a `ServoFault`.

Safe stops. Nothing here switches torque off on an error: an SO-101 without torque folds
under its own weight. A move not done within `move_timeout` is an `ArmError` naming each
joint still off and by how much; the joints are then told to hold where they stopped
(goal := present position), torque on. A bus failure (a silent servo, a bad checksum, a
servo fault, the port gone) is a `feetech.BusError`, an `ArmError` too: the servos keep
their last goals, torque on. The play loop stops on either with its state saved. `close()`
leaves torque on; only `shutdown()` (an operator's call) switches it off, after parking.

Set-up it relies on, and does not write (it writes no EEPROM): the servos hold the
calibration of `lerobot-calibrate` (checked at `connect`), and the gains and gripper torque
limit that LeRobot's `SO101Follower.configure()` leaves (P 16, I 0, D 32; the gripper's
Max_Torque_Limit 500, Protection_Current 250, Overload_Torque 25).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Mapping, Sequence

from jaxcur.core.checks import ConfigError, check_int, fail, is_int, is_real
from jaxcur.robot.backends.feetech import (
    ACCELERATION,
    DEFAULT_BAUDRATE,
    GOAL_POSITION,
    GOAL_VELOCITY,
    OPERATING_MODE,
    PRESENT_POSITION,
    STS3215_MODEL_NUMBER,
    Feedback,
    FeetechBus,
    ServoError,
    ServoFault,
)
from jaxcur.robot.backends.feetech_calibration import (
    TICKS_PER_TURN,
    Calibration,
    MotorCalibration,
    load_calibration,
    percent_to_ticks,
    radians_to_ticks,
    read_calibration,
    ticks_to_percent,
    ticks_to_radians,
)
from jaxcur.robot.geometry import BasePose, to_base
from jaxcur.robot.kinematics import so101
from jaxcur.robot.seams import ArmError, Workspace, WorkspaceError

__all__ = [
    "GRIPPER",
    "MOTORS",
    "SO101Arm",
    "SO101Config",
    "arm_to_table",
    "joint_limits",
    "table_to_arm",
    "unreachable",
]

log = logging.getLogger("so101")

Pose = tuple[float, float, float, float]  # table x, y, z metres; the gripper's yaw, rad
GRIPPER = "gripper"
MOTORS = (*so101.JOINTS, GRIPPER)  # the calibration file's motor names, bus order
TOP_DOWN = 0.02  # rad: a pose whose tool is this close to vertical counts as top-down
MAX_ACCELERATION = 254  # LeRobot's Maximum_Acceleration for the STS series
YAWS = (0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4)  # yaws checked for reach (mod pi)


# --- frames -------------------------------------------------------------------------------


def table_to_arm(x: float, y: float, z: float, yaw: float, base: BasePose) -> so101.Grasp:
    """A table pose (metres, the gripper's yaw) -> the same in the arm's base frame
    (`geometry.to_base`), its yaw wrapped into [-pi, pi]."""
    ax, ay, az, turn = to_base(x, y, z, yaw, base)
    return ax, ay, az, math.remainder(turn, 2 * math.pi)


def arm_to_table(x: float, y: float, z: float, yaw: float, base: BasePose) -> Pose:
    """The inverse of `table_to_arm`."""
    c, s = math.cos(base.yaw), math.sin(base.yaw)
    return (
        base.x + c * x - s * y,
        base.y + s * x + c * y,
        base.z + z,
        math.remainder(yaw + base.yaw, 2 * math.pi),
    )


def joint_limits(calibration: Calibration) -> so101.Limits:
    """Each joint's range: the model's (`so101.LIMITS`) within the calibration's. Both hold
    angle 0 (the middle of the calibrated range), so neither is ever empty."""
    lower, upper = [], []
    for name, low, high in zip(so101.JOINTS, *so101.LIMITS, strict=True):
        motor = calibration[name]
        ends = sorted(ticks_to_radians(t, motor) for t in (motor.range_min, motor.range_max))
        lower.append(max(low, ends[0]))
        upper.append(min(high, ends[1]))
    return so101.Limits(lower=tuple(lower), upper=tuple(upper))  # type: ignore[arg-type]


def unreachable(
    points: Sequence[tuple[float, float, float]],
    base: BasePose,
    limits: so101.Limits = so101.LIMITS,
    yaws: Sequence[float] = YAWS,
) -> list[Pose]:
    """The table poses among `points` x `yaws` with no top-down solution within `limits`
    (at the yaw or at yaw + pi)."""
    return [
        (x, y, z, yaw)
        for x, y, z in points
        for yaw in yaws
        if not so101.reachable(*table_to_arm(x, y, z, yaw, base), limits)
    ]


# --- configuration ------------------------------------------------------------------------

# The rig of configs/robot/so101.yaml, which tests/robot/backends/test_so101.py checks: the
# arm on a 7 cm riser, its pan axis 0.157 m behind the play area's centre, facing it.
BASE = BasePose(x=0.0, y=-0.157 - so101.PAN_AXIS[0], z=0.07, yaw=math.pi / 2)
WORKSPACE = Workspace(x=(-0.09, 0.09), y=(-0.06, 0.06), z=(0.01, 0.12))


@dataclasses.dataclass(frozen=True)
class SO101Config:
    """How to reach the SO-101, where it stands on the table, and how it moves and grasps.

    Positions of the gripper are LeRobot's (`MotorNormMode.RANGE_0_100`): per cent of its
    calibrated range. `speed` and `acceleration` are written to every servo at `connect`:
    Goal_Velocity (ticks/s) and Acceleration (100 ticks/s^2 a unit), the two limits
    FTServo's `SMS_STS::WritePosEx` sends with a goal (docs/robot.md: not yet measured on
    an arm). Built
    from a config file's mapping with `jaxcur.config.from_mapping(SO101Config, raw,
    "so101")`.
    """

    port: str = "/dev/ttyACM0"  # the bus adapter's serial port
    baudrate: int = DEFAULT_BAUDRATE  # the STS3215's factory rate, LeRobot's
    calibration: str = ""  # the file of lerobot-calibrate (required)
    bus_timeout: float = 0.1  # s one request waits for an answer
    bus_retries: int = 2  # requests sent again after no answer or a bad checksum
    base: BasePose = BASE
    workspace: Workspace = WORKSPACE
    park: Pose = (0.0, -0.06, 0.12, 0.0)  # the out-of-view pose (table x, y, z, yaw)
    path_step: float = 0.02  # m between waypoints of a move
    tolerance: int = 8  # ticks from its goal at which a joint has arrived
    move_timeout: float = 5.0  # s for each waypoint to be reached
    poll_s: float = 0.01  # s between reads while a move or the gripper runs
    speed: int = 1000  # ticks/s, Goal_Velocity
    acceleration: int = 50  # 100 ticks/s^2, Acceleration
    gripper_open: float = 80.0  # % of the gripper's range: open, clearing a block
    gripper_closed: float = 0.0  # %: closed on nothing
    grasp_margin: float = 10.0  # %: stopped this far short of closed holds a block
    gripper_squeeze: float = 3.0  # %: the goal held past where the fingers stopped
    gripper_settle_s: float = 0.2  # s standing still that counts as stopped
    gripper_timeout: float = 3.0  # s for the gripper to stop

    def __post_init__(self) -> None:
        for key in ("port", "calibration"):
            value = getattr(self, key)
            if not isinstance(value, str) or not value or value == "???":
                what = "a serial port path" if key == "port" else _CALIBRATION_FILE
                fail(f"so101.{key}", value, f"expected {what}")
        check_int("so101.baudrate", self.baudrate, 1)
        check_int("so101.bus_retries", self.bus_retries, 0)
        check_int("so101.tolerance", self.tolerance, 1)
        for key, top in (("speed", GOAL_VELOCITY.bounds[1]), ("acceleration", MAX_ACCELERATION)):
            value = getattr(self, key)
            if not is_int(value) or not 0 <= value <= top:
                fail(f"so101.{key}", value, f"expected an integer in [0, {top}]")
        for key in (
            "bus_timeout",
            "path_step",
            "move_timeout",
            "poll_s",
            "gripper_settle_s",
            "gripper_timeout",
        ):
            value = getattr(self, key)
            if not is_real(value) or value <= 0:
                fail(f"so101.{key}", value, "expected a number > 0")
        if not isinstance(self.base, BasePose) or not all(
            is_real(getattr(self.base, k)) for k in ("x", "y", "z", "yaw")
        ):
            fail("so101.base", self.base, "expected x, y, z in metres and yaw in radians")
        if not isinstance(self.workspace, Workspace):
            fail("so101.workspace", self.workspace, "expected a Workspace")
        if len(self.park) != 4 or not all(is_real(v) for v in self.park):
            fail("so101.park", self.park, "expected 4 finite numbers (x, y, z metres, yaw)")
        if not self.workspace.contains(*self.park[:3]):
            fail("so101.park", self.park, "expected a pose inside so101.workspace")
        for key in ("gripper_open", "gripper_closed", "grasp_margin", "gripper_squeeze"):
            value = getattr(self, key)
            if not is_real(value) or not 0 <= value <= 100:
                fail(f"so101.{key}", value, "expected a per cent of the gripper's range, 0-100")
        travel = abs(self.gripper_open - self.gripper_closed)
        if not self.grasp_margin < travel:
            fail(
                "so101.grasp_margin",
                self.grasp_margin,
                f"expected less than |gripper_open - gripper_closed| = {travel:g}",
            )


_CALIBRATION_FILE = (
    "the path of the calibration file lerobot-calibrate wrote (~/.cache/huggingface/lerobot/"
    "calibration/robots/so101_follower/NAME.json; docs/robot.md)"
)


def _calibration(config: SO101Config) -> dict[str, MotorCalibration]:
    """The calibration file, with a motor for each of `MOTORS`."""
    calibration = load_calibration(config.calibration)
    missing = [name for name in MOTORS if name not in calibration]
    if missing:
        raise ConfigError(
            f"{config.calibration}: no motor {missing} (an SO-101 follower's file names "
            f"{list(MOTORS)})"
        )
    return {name: calibration[name] for name in MOTORS}


# --- the arm ------------------------------------------------------------------------------


class SO101Arm:
    """The `Arm` seam on an SO-101 over its Feetech bus, in table coordinates.

    `calibration` is the calibration file's content (by default read from
    `config.calibration`, a `ConfigError` if it is not one). Use `connect()` and `close()`,
    or a `with` block; neither switches torque off (see the module docstring).
    """

    def __init__(self, config: SO101Config, calibration: Calibration | None = None) -> None:
        self.config = config
        self.workspace = config.workspace
        self.calibration = dict(calibration) if calibration is not None else _calibration(config)
        self.limits = joint_limits(self.calibration)
        self.bus: FeetechBus | None = None
        self._ids = [self.calibration[name].id for name in MOTORS]
        self._joint_ids = self._ids[:-1]
        self._gripper = self.calibration[GRIPPER]
        self._pose: Pose | None = None  # the last pose reached; None: to be read

    # -- connection --

    def connect(self) -> None:
        """Opens the bus; pings the six servos; checks that each is an STS3215 in position
        mode holding the calibration file, that every joint lies in its calibrated range,
        and that the park pose is in reach; writes speed and acceleration, sets each goal
        to where the servo is, switches torque on and opens the gripper (dropping what it
        held). The joints do not move. A failure closes the bus and raises."""
        cfg = self.config
        self.close()
        self.bus = FeetechBus.open(
            cfg.port, baudrate=cfg.baudrate, timeout=cfg.bus_timeout, retries=cfg.bus_retries
        )
        try:
            self._check_servos(self.bus)
            if unreachable([cfg.park[:3]], cfg.base, self.limits, (cfg.park[3],)):
                raise ArmError(
                    f"so101.park={list(cfg.park)} is out of this arm's top-down reach within "
                    f"its joint limits (the model's and {cfg.calibration}'s ranges)"
                )
            present = self.bus.sync_read(PRESENT_POSITION, self._ids)
            self.bus.sync_write(GOAL_VELOCITY, dict.fromkeys(self._ids, cfg.speed))
            self.bus.sync_write(ACCELERATION, dict.fromkeys(self._ids, cfg.acceleration))
            self.bus.sync_write(GOAL_POSITION, present)  # torque on must not jump anywhere
            self.bus.set_torque(self._ids, True)
            self.release()  # the primitives start from an open gripper
        except BaseException:
            self.close()
            raise
        self._pose = None

    def _check_servos(self, bus: FeetechBus) -> None:
        """ArmError unless every servo answers as an STS3215 in position mode, holds the
        calibration file and reads a position in its calibrated range (a tolerance over)."""
        for name, motor in self.calibration.items():
            model = bus.ping(motor.id)
            if model != STS3215_MODEL_NUMBER:
                raise ArmError(
                    f"servo {motor.id} ({name}) is model {model}, not an STS3215 "
                    f"({STS3215_MODEL_NUMBER}): is the port another arm's?"
                )
            mode = bus.read(motor.id, OPERATING_MODE)
            if mode != 0:
                raise ArmError(
                    f"servo {motor.id} ({name}) is in operating mode {mode}, not 0 (position): "
                    "run LeRobot's so101_follower once to configure it"
                )
        held = read_calibration(bus, self.calibration)
        wrong = [
            f"{name} (servo {motor.id}) holds {key}={getattr(held[name], key)}, the file "
            f"{getattr(motor, key)}"
            for name, motor in self.calibration.items()
            for key in ("homing_offset", "range_min", "range_max")
            if getattr(held[name], key) != getattr(motor, key)
        ]
        if wrong:
            raise ArmError(
                f"the servos do not hold {self.config.calibration}: {'; '.join(wrong)}. "
                "Point robot.so101.calibration at this arm's file, or run lerobot-calibrate "
                "again; refusing to move an arm whose angles would be wrong"
            )
        present = bus.sync_read(PRESENT_POSITION, self._ids)
        slack = self.config.tolerance
        outside = [
            f"{name} reads {present[motor.id]} (range [{motor.range_min}, {motor.range_max}])"
            for name, motor in self.calibration.items()
            if not motor.range_min - slack <= present[motor.id] <= motor.range_max + slack
        ]
        if outside:
            raise ArmError(
                f"joints outside their calibrated ranges: {'; '.join(outside)}; the "
                "calibration does not fit this arm: run lerobot-calibrate again"
            )

    def close(self) -> None:
        """Closes the bus with torque left on: the arm holds where it is. Idempotent."""
        if self.bus is not None:
            self.bus.close()
            self.bus = None
            log.info("the SO-101's bus is closed, its torque left as it was")
        self._pose = None

    def shutdown(self) -> Pose:
        """Parks the arm (`move_out_of_view`), reads the park pose back, switches torque off
        on every servo and closes; returns the pose read back. Support the arm: without
        torque it folds under its own weight. If parking fails, torque stays on and the
        ArmError propagates."""
        self.move_out_of_view()
        parked = self.position()
        self._connected().set_torque(self._ids, False)
        self.close()
        return parked

    def __enter__(self) -> SO101Arm:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- queries --

    def joints(self) -> so101.Joints:
        """The five joints' angles now (radians, `so101.JOINTS` order)."""
        present = self._connected().sync_read(PRESENT_POSITION, self._joint_ids)
        angles = (
            ticks_to_radians(present[self.calibration[name].id], self.calibration[name])
            for name in so101.JOINTS
        )
        return tuple(angles)  # type: ignore[return-value]

    def position(self) -> Pose:
        """The grasp point's table pose now, by forward kinematics of the joints read."""
        return arm_to_table(*so101.forward(self.joints()), self.config.base)

    def gripper(self) -> float:
        """The gripper's position now, % of its calibrated range."""
        return ticks_to_percent(self._gripper_feedback().position, self._gripper)

    # -- the Arm primitives --

    def reach(self, x: float, y: float, z: float, yaw: float) -> None:
        """Moves the gripper (open, or holding a block) to hover at (x, y, z) with `yaw`:
        straight up to the higher of the two heights, across, then straight down."""
        self.workspace.check(x, y, z)
        start, current = self._here()
        if start is None:
            self._move(None, current, [(x, y, z, yaw)])
            return
        top = max(start[2], z)
        self._move(start, current, [(*start[:2], top, start[3]), (x, y, top, yaw), (x, y, z, yaw)])

    def move_down(self, z: float) -> None:
        """Lowers the gripper straight down to height z."""
        self._vertical(z, down=True)

    def move_up(self, z: float) -> None:
        """Raises the gripper straight up to height z."""
        self._vertical(z, down=False)

    def grasp(self) -> bool:
        """Closes the gripper until it stops; True if it stopped on a block (more than
        `grasp_margin` short of closed), which it then holds `gripper_squeeze` tighter.

        ArmError if the fingers did not move towards closed (a jammed gripper would
        otherwise read as holding)."""
        cfg = self.config
        start = self.gripper()
        stop = self._gripper_to(cfg.gripper_closed)
        closing = math.copysign(1.0, cfg.gripper_closed - cfg.gripper_open)
        if (stop - start) * closing <= self._gripper_tolerance():
            raise ArmError(
                f"the gripper did not close: {start:.1f} % -> {stop:.1f} % of its range "
                f"(so101.gripper_closed={cfg.gripper_closed}); torque stays on"
            )
        held = abs(stop - cfg.gripper_closed) > cfg.grasp_margin
        if held:
            squeezed = min(max(stop + closing * cfg.gripper_squeeze, 0.0), 100.0)
            self._goals({self._gripper.id: percent_to_ticks(squeezed, self._gripper)})
        return held

    def release(self) -> None:
        """Opens the gripper; ArmError if something stops it more than `grasp_margin` short
        of open (it may still hold the block)."""
        cfg = self.config
        stop = self._gripper_to(cfg.gripper_open)
        if abs(stop - cfg.gripper_open) > cfg.grasp_margin:
            raise ArmError(
                f"the gripper stopped at {stop:.1f} % opening to {cfg.gripper_open} %: "
                "something holds it; it holds there, torque on"
            )

    def move_out_of_view(self) -> None:
        """Up to the park height, across to `config.park` (a `reach`)."""
        self.reach(*self.config.park)

    # -- internals --

    def _connected(self) -> FeetechBus:
        if self.bus is None:
            raise ArmError("the SO-101 is not connected: call connect() (or use `with`)")
        return self.bus

    def _here(self) -> tuple[Pose | None, so101.Joints]:
        """The pose to move from (None where the arm is not top-down in the workspace, and
        no move has ended since `connect`) and the joints now."""
        current = self.joints()
        if self._pose is not None:
            return self._pose, current
        pose = arm_to_table(*so101.forward(current), self.config.base)
        top_down = abs(current[1] + current[2] + current[3] - math.pi / 2) < TOP_DOWN
        return (pose if top_down and self.workspace.contains(*pose[:3]) else None), current

    def _vertical(self, z: float, down: bool) -> None:
        start, current = self._here()
        name = "move_down" if down else "move_up"
        if start is None:
            raise ArmError(
                f"{name}(z={z:.4f}) needs a top-down pose to move from; the arm's joints read "
                f"{[round(q, 3) for q in current]} rad: reach a pose first"
            )
        x, y, z0, yaw = start
        if (z > z0 + 1e-6) if down else (z < z0 - 1e-6):
            side = "above" if down else "below"
            raise ArmError(f"{name}(z={z:.4f}) is {side} the gripper (z={z0:.4f})")
        self.workspace.check(x, y, z)
        self._move(start, current, [(x, y, z, yaw)])

    def _move(self, start: Pose | None, current: so101.Joints, legs: list[Pose]) -> None:
        """Straight lines from `start` through `legs` (one joint-space move to the last leg
        where `start` is None), every waypoint solved before the first goal is sent."""
        for leg in legs:
            self.workspace.check(*leg[:3])
        plan = []
        for pose in _waypoints(start, legs, self.config.path_step):
            q = so101.inverse(*table_to_arm(*pose, self.config.base), current, self.limits)
            if q is None:
                raise WorkspaceError(
                    f"(x={pose[0]:.4f}, y={pose[1]:.4f}, z={pose[2]:.4f}, yaw={pose[3]:.3f}) "
                    "is out of the SO-101's top-down reach within its joint limits (the "
                    "model's and the calibration's); nothing was moved"
                )
            try:
                ticks = {
                    self.calibration[name].id: radians_to_ticks(angle, self.calibration[name])
                    for name, angle in zip(so101.JOINTS, q, strict=True)
                }
            except ValueError as error:  # an angle on a limit, rounded past its range
                raise WorkspaceError(f"{_shown(pose)}: {error}; nothing was moved") from None
            plan.append((pose, ticks))
            current = q
        self._pose = None  # unknown until the move ends
        previous = self._connected().sync_read(PRESENT_POSITION, list(plan[0][1]))
        for pose, ticks in plan:
            self._waypoint(ticks, previous)
            self._wait(ticks, pose, legs[-1])
            previous = dict(ticks)
        self._pose = legs[-1]

    def _goals(self, ticks: Mapping[int, int]) -> None:
        self._connected().sync_write(GOAL_POSITION, ticks)

    def _waypoint(self, ticks: Mapping[int, int], previous: Mapping[int, int]) -> None:
        """Sends a waypoint's goals, each joint's Goal_Velocity in proportion to how far it
        turns from `previous` (`speed` for the farthest), so that all arrive together: the
        joints move along the line between the waypoints in joint space, and the fingers
        stay near the straight line in table space."""
        turns = {i: abs(ticks[i] - previous[i]) for i in ticks}
        far = max(turns.values())
        speed = self.config.speed
        speeds = {
            i: max(1, round(speed * turn / far)) if far else speed for i, turn in turns.items()
        }
        self._connected().sync_write(GOAL_VELOCITY, speeds)
        self._goals(ticks)

    def _wait(self, goals: Mapping[int, int], pose: Pose, target: Pose) -> None:
        """Polls until every joint is within `tolerance` of its goal; ArmError after
        `move_timeout`, the joints told to hold where they stopped."""
        cfg = self.config
        bus = self._connected()
        ids = list(goals)
        deadline = time.monotonic() + cfg.move_timeout
        while True:
            present = bus.sync_read(PRESENT_POSITION, ids)
            if all(abs(goals[i] - present[i]) <= cfg.tolerance for i in ids):
                return
            if time.monotonic() >= deadline:
                bus.sync_write(GOAL_POSITION, present)
                names = {motor.id: name for name, motor in self.calibration.items()}
                off = [
                    f"{names[i]} {goals[i] - present[i]:+d} ticks "
                    f"({(goals[i] - present[i]) * 2 * math.pi / TICKS_PER_TURN:+.3f} rad)"
                    for i in ids
                    if abs(goals[i] - present[i]) > cfg.tolerance
                ]
                raise ArmError(
                    f"the move to {_shown(target)} did not reach its waypoint {_shown(pose)} in "
                    f"{cfg.move_timeout:g} s (so101.move_timeout): {', '.join(off)} from the "
                    f"goal (so101.tolerance={cfg.tolerance}); each joint now holds where it "
                    "stopped, torque on"
                )
            time.sleep(cfg.poll_s)

    def _gripper_tolerance(self) -> float:
        motor = self._gripper
        return self.config.tolerance * 100 / (motor.range_max - motor.range_min)

    def _gripper_feedback(self) -> Feedback:
        """The gripper's feedback; ServoFault for any flag but overload, which a gripper
        stalled on a block may raise."""
        feedback = self._connected().feedback([self._gripper.id])[self._gripper.id]
        if feedback.faults & ~ServoError.OVERLOAD:
            raise ServoFault(self._gripper.id, feedback.faults)
        return feedback

    def _gripper_to(self, percent: float) -> float:
        """Sends the gripper towards `percent` and waits until it is there or has stood
        still `gripper_settle_s`; returns where it stopped (%)."""
        cfg, motor = self.config, self._gripper
        goal = percent_to_ticks(percent, motor)
        self._goals({motor.id: goal})
        now = time.monotonic()
        deadline = now + cfg.gripper_timeout
        still_since, still_at = now, None
        while True:
            position = self._gripper_feedback().position
            if abs(position - goal) <= cfg.tolerance:
                return ticks_to_percent(position, motor)
            now = time.monotonic()
            if still_at is None or abs(position - still_at) > cfg.tolerance:
                still_since, still_at = now, position
            elif now - still_since >= cfg.gripper_settle_s:
                return ticks_to_percent(position, motor)
            if now >= deadline:
                raise ArmError(
                    f"the gripper was still moving {cfg.gripper_timeout:g} s after its goal "
                    f"{percent:g} % (at {ticks_to_percent(position, motor):.1f} %); torque on"
                )
            time.sleep(cfg.poll_s)


def _shown(pose: Pose) -> str:
    x, y, z, yaw = pose
    return f"(x={x:.4f}, y={y:.4f}, z={z:.4f}, yaw={yaw:.3f})"


def _waypoints(start: Pose | None, legs: Sequence[Pose], step: float) -> list[Pose]:
    """The poses along straight lines from `start` through `legs`, at most `step` apart;
    the yaw turns the short way modulo pi (the gripper's symmetry). Just the last leg's
    end where `start` is None."""
    if start is None:
        return [legs[-1]]
    points, here = [], start
    for leg in legs:
        distance = math.dist(here[:3], leg[:3])
        turn = math.remainder(leg[3] - here[3], math.pi)
        if distance < 1e-9 and abs(turn) < 1e-9:
            continue
        count = max(1, math.ceil(distance / step))
        for k in range(1, count + 1):
            t = k / count
            points.append(
                (
                    here[0] + t * (leg[0] - here[0]),
                    here[1] + t * (leg[1] - here[1]),
                    here[2] + t * (leg[2] - here[2]),
                    here[3] + t * turn,
                )
            )
        here = (*leg[:3], here[3] + turn)
    return points or [legs[-1]]
