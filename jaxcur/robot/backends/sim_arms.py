"""The stand-in's articulated arms: where a Katana 6M180 or an SO-101 stands on its table,
what it reaches from there, and its inverse kinematics in table coordinates.

`SimConfig.arm` picks one (`ARMS`); "ideal" is the mocap gripper with its weld, which has no
mount. A mount gives the arm's MJCF at its base pose (`jaxcur.robot.kinematics.mjcf`), what
stands under it, its play area and workspace box (reached at every height the loop uses and
every yaw, or yaw + pi: tests/robot/backends/test_sim_arms.py), its park pose (joint angles
that leave the play area in the camera's view) and `solve`, the joint angles that put the
grasp point at a table pose. Nothing here imports MuJoCo.

* **Katana 6M180**: the rig of configs/robot/katana.yaml, through the adapter's own frames
  (`jaxcur.robot.backends.katana.table_to_arm`) and KNI's IK (`kinematics.katana`): its base
  on the table 0.18 m behind the play area's centre, the gripper tilted 17 degrees from the
  vertical, the paper's play area (|x| <= 0.14, |y| <= 0.10 m).
* **SO-101**: top-down (`kinematics.so101.inverse`), its pan axis 0.16 m behind the play
  area's centre, facing it, on a 0.10 m riser. Straight down it reaches nothing higher than
  about 0.09 m above its base plate, and the loop carries blocks at the travel height
  (`MotorConfig.travel_height`, 0.12 m, above a 3-stack with a block in hand); on the riser
  every height from 0.01 to 0.12 m is reached over a play area |x| <= 0.13, |y| <= 0.06 m,
  the widest such box found for a base outside the play area.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar, Protocol

import numpy as np

from jaxcur.robot.backends.katana import BasePose, table_to_arm
from jaxcur.robot.geometry import BLOCK_SIZE, BOARD_POSITIONS, FINGER, FINGER_X, PLAY_AREA
from jaxcur.robot.kinematics import katana, mjcf, so101
from jaxcur.robot.pipeline.safety import SafetyConfig
from jaxcur.robot.seams import ArmError, Workspace, WorkspaceError

if TYPE_CHECKING:  # the mounts are read where MuJoCo is not (`rigs`); the arm runs on a Sim
    from jaxcur.robot.backends.sim import Sim

ARMS = ("ideal", "katana", "so101")  # `SimConfig.arm`: the mocap gripper, or a real arm's model
# The gap the fingers open to (of `mjcf.GAP_MAX`): 3 mm each side of a block, so the open
# pads' outer faces lie where the safety monitor's fingers end, its margin included
# (`pipeline.safety.fingers`: `FINGER_X + FINGER[0] + margin`; the pads are 2 FINGER[0] thick).
OPEN_GAP = 2 * (FINGER_X + FINGER[0] + SafetyConfig().margin - 2 * FINGER[0])
Joints = tuple[float, ...]  # an arm's joint angles, radians, in its `mjcf.ArmModel.joints` order


class Mount(Protocol):
    """An articulated arm as the stand-in mounts it."""

    name: ClassVar[str]

    @property
    def play_area(self) -> tuple[float, float]:
        """|x|, |y| limits of floor placements, m."""
        ...

    @property
    def workspace(self) -> Workspace:
        """The box every target lies in, checked before each move."""
        ...

    @property
    def park(self) -> Joints:
        """Joint angles that leave the play area in the camera's view."""
        ...

    @property
    def boards(self) -> tuple[tuple[float, float], ...]:
        """Where the calibration board is laid (its centre, table m) to be seen whole."""
        ...

    def model(self) -> mjcf.ArmModel:
        """The arm's MJCF at its base pose."""
        ...

    def stand(self) -> str:
        """MJCF geoms for `<worldbody>` that the base stands on ("" for the table itself)."""
        ...

    def solutions(self, x: float, y: float, z: float, yaw: float) -> list[Joints]:
        """Every set of joint angles within the limits that puts the grasp point at
        (x, y, z) table metres with the fingers' closing axis at `yaw` or `yaw + pi`."""
        ...


def by_distance(found: Sequence[Joints], current: Sequence[float] | np.ndarray) -> list[Joints]:
    """The solutions of `found`, nearest `current` (in joint space) first."""
    return sorted(found, key=lambda q: sum((a - b) ** 2 for a, b in zip(q, current, strict=True)))


def _riser(x: float, y: float, height: float, half: float) -> str:
    """A grey box `height` tall, `2 half` square, centred under (x, y): what a base stands on."""
    return (
        f'<geom name="riser" type="box" size="{half:.10g} {half:.10g} {height / 2:.10g}" '
        f'pos="{x:.10g} {y:.10g} {height / 2:.10g}" rgba="0.45 0.45 0.47 1" material="matte"/>'
    )


KATANA_BASE = BasePose(0.0, -0.20, 0.30, 0.0)
KATANA_WORKSPACE = Workspace(x=(-0.15, 0.15), y=(-0.11, 0.11), z=(0.01, 0.12))
SO101_WORKSPACE = Workspace(x=(-0.14, 0.14), y=(-0.07, 0.07), z=(0.01, 0.12))


@dataclasses.dataclass(frozen=True)
class KatanaMount:
    """The Katana 6M180 as configs/robot/katana.yaml stands the real one (its `base` and
    `pitch`; tests/robot/backends/test_sim_arms.py checks they agree). KNI's IK may tilt the
    gripper 17 degrees towards the arm or away from it; the solution nearest the current
    joints is taken, of those at `yaw` and at `yaw + pi` (the adapter tries yaw + pi only
    when yaw has none: here both are weighed, so the wrist turns the least)."""

    name: ClassVar[str] = "katana"
    base: BasePose = KATANA_BASE  # KNI's origin, table m
    pitch: float = 2.95  # theta of KNI's TPos: 11 degrees from straight down
    play_area: tuple[float, float] = PLAY_AREA
    workspace: Workspace = KATANA_WORKSPACE
    park: Joints = (4.71, 2.0, 1.0, 4.7, 3.14)
    boards: tuple[tuple[float, float], ...] = BOARD_POSITIONS

    def model(self) -> mjcf.ArmModel:
        return mjcf.katana(
            (self.base.x, self.base.y, self.base.z - katana.BASE_HEIGHT), self.base.yaw
        )

    def stand(self) -> str:
        return _riser(self.base.x, self.base.y, self.base.z - katana.BASE_HEIGHT, 0.07)

    def solutions(self, x: float, y: float, z: float, yaw: float) -> list[Joints]:
        return [
            q
            for flip in (0.0, math.pi)
            for q in katana.ik_solutions(table_to_arm(x, y, z, yaw + flip, self.base, self.pitch))
        ]


@dataclasses.dataclass(frozen=True)
class SO101Mount:
    """The SO-101 on a riser, facing the play area, gripper straight down."""

    name: ClassVar[str] = "so101"
    pan_axis: tuple[float, float] = (0.0, -0.16)  # where its pan axis stands, table m
    heading: float = math.pi / 2  # its base x axis (forward at zero pan) on the table
    riser: float = 0.10  # m, the box its base plate stands on
    play_area: tuple[float, float] = (0.13, 0.06)
    workspace: Workspace = SO101_WORKSPACE
    park: Joints = (0.0, -1.6, 0.3, 0.5, -1.52)
    # the stand-in's board positions moved 3 cm away from the riser, which hides a corner
    boards: tuple[tuple[float, float], ...] = (
        (0.0, 0.0),
        (-0.08, -0.03),
        (0.08, -0.03),
        (-0.08, 0.06),
        (0.08, 0.06),
    )

    def _origin(self) -> tuple[float, float]:
        """The base frame's origin on the table: the pan axis sits at `so101.PAN_AXIS`."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        px, py = so101.PAN_AXIS
        return self.pan_axis[0] - (c * px - s * py), self.pan_axis[1] - (s * px + c * py)

    def model(self) -> mjcf.ArmModel:
        return mjcf.so101((*self._origin(), self.riser), self.heading)

    def stand(self) -> str:
        return _riser(*self.pan_axis, self.riser, 0.06)

    def solutions(self, x: float, y: float, z: float, yaw: float) -> list[Joints]:
        ox, oy = self._origin()
        c, s = math.cos(self.heading), math.sin(self.heading)
        dx, dy = x - ox, y - oy
        return list(
            so101.solutions(c * dx + s * dy, -s * dx + c * dy, z - self.riser, yaw - self.heading)
        )


MOUNTS: dict[str, Mount] = {"katana": KatanaMount(), "so101": SO101Mount()}


# --- the Arm seam on an articulated arm --------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Motion:
    """How `ArticulatedSimArm` drives the servos, and what it calls a failed move."""

    pace: float = 0.5  # of each servo's top speed, the fastest a planned move turns it
    waypoint: float = 0.005  # m between the IK solutions of a linear move
    jump: float = 0.2  # rad: a joint turning more between waypoints has no continuous path
    tick: float = 0.002  # s between servo targets
    stall: float = 0.05  # rad a joint may lag its moving target before the move is a stall
    settle_tolerance: float = 0.005  # rad from the target where a joint has arrived
    settle_speed: float = 0.05  # rad/s under which a joint is still
    settle_timeout: float = 1.0  # s after the last target for the joints to settle
    pose_tolerance: float = 0.005  # m between the grasp point and the target, once settled
    held_gap: float = BLOCK_SIZE / 2  # m: closed fingers farther apart hold a block
    gripper_timeout: float = 1.0  # s for the fingers to stop


class ArticulatedSimArm:
    """The `Arm` seam on the stand-in's Katana or SO-101 (`SimConfig.arm`), through its
    servos (`Sim.set_joint_targets`, `Sim.step`) as a driver would drive the real arm.

    Moves as the Katana adapter's: `reach` is point to point (the joints interpolated from
    where they are to the IK solution of the target nearest them), `move_down` and `move_up`
    are linear (IK solutions every `Motion.waypoint` along the vertical line), and
    `move_out_of_view` rises to the workspace's top, then turns the joints to the mount's
    park pose. Each move is planned whole before the servos get a target: a target outside
    the workspace, with no IK solution, or a line the joints cannot follow continuously is a
    `WorkspaceError`, nothing moved. The servos get targets every `Motion.tick`, eased in and
    out, no joint faster than `Motion.pace` of its top speed nor the grasp point faster than
    `SimConfig.speed` on average; the move is an `ArmError` when a joint lags its target by
    more than `Motion.stall` (a link pushing on something it cannot move), when the joints
    have not settled `Motion.settle_timeout` after the last target, or when the grasp point
    then lies more than `Motion.pose_tolerance` from the target (an honest read-back, as the
    Katana adapter's). The fingers hold a block by friction alone: `grasp` closes them and
    reads the gap; a gap under `Motion.held_gap` closed on nothing. A block that slips from
    the fingers later is left where it falls, for perception and memory to find.

    Placement noise, as `SimArm`'s: each `reach` with a block held lands `N(0,
    placement_noise^2)` off the commanded x and y. The fault injector's `slip_next` makes the
    next grasp close through the block (its pads touch nothing for that grasp): it reads as
    a grasp on nothing.
    """

    def __init__(self, sim: Sim, seed: int = 0, motion: Motion = Motion()) -> None:
        if sim.mount is None:
            raise ValueError("ArticulatedSimArm needs an articulated arm: SimConfig.arm")
        self.sim, self.mount, self.motion = sim, sim.mount, motion
        self.workspace = sim.workspace
        self.rng = np.random.default_rng(seed)
        self.slip_next = False  # set by the fault injector: the next grasp closes on nothing
        self.holding = False  # the last grasp closed on a block and it was not released since
        self._pose: tuple[float, float, float, float] | None = None  # the last target reached
        self._error = (0.0, 0.0)  # m: where the last reach's positioning error put it, in x, y
        _, speeds = sim.servo_limits()
        self._speeds = motion.pace * speeds[:-1]  # rad/s, each joint's planned top speed

    def connect(self) -> None:
        """Nothing to open: the stand-in is ready when built."""

    def close(self) -> None:
        """Nothing to close: the simulation outlives the arm."""

    def shutdown(self) -> None:
        """Parks the arm; the stand-in has no motors to switch off nor a pose to read."""
        self.move_out_of_view()

    # -- the primitives --

    def reach(self, x: float, y: float, z: float, yaw: float) -> None:
        self.workspace.check(x, y, z)
        error = (0.0, 0.0)
        if self.holding and self.sim.config.placement_noise > 0:
            dx, dy = self.rng.normal(0.0, self.sim.config.placement_noise, 2)
            error = (float(dx), float(dy))
        ex, ey = x + error[0], y + error[1]
        q = self._solution(ex, ey, z, yaw)
        self._drive(np.array([self._joints(), q]), distance=self._distance((ex, ey, z)))
        self._arrived((x, y, z, yaw), error)

    def move_down(self, z: float) -> None:
        x, y, z0, yaw = self._here()
        if z > z0 + 1e-9:
            raise ArmError(f"move_down(z={z:.4f}) is above the gripper (z={z0:.4f})")
        self._linear(x, y, z0, z, yaw)

    def move_up(self, z: float) -> None:
        x, y, z0, yaw = self._here()
        if z < z0 - 1e-9:
            raise ArmError(f"move_up(z={z:.4f}) is below the gripper (z={z0:.4f})")
        self._linear(x, y, z0, z, yaw)

    def grasp(self) -> bool:
        slip, self.slip_next = self.slip_next, False
        if slip:
            self.sim.set_pad_contacts(False)
        try:
            gap = self._gripper(0.0)
            if slip:  # open again before the pads touch the world again: clear of the block
                self._gripper(OPEN_GAP)
        finally:
            self.sim.set_pad_contacts(True)
        self.holding = not slip and gap > self.motion.held_gap
        return self.holding

    def release(self) -> None:
        self._gripper(OPEN_GAP)
        self.holding = False
        self.sim.settle()

    def move_out_of_view(self) -> None:
        top = self.workspace.z[1]
        if self._pose is not None and self._pose[2] < top:
            self.move_up(top)
        self._drive(np.array([self._joints(), self.mount.park]))
        self._pose = None

    # -- planning --

    def _joints(self) -> np.ndarray:
        return self.sim.joint_positions()[:-1]

    def _here(self) -> tuple[float, float, float, float]:
        """The last target reached; the grasp site's pose where there is none (parked)."""
        if self._pose is not None:
            return self._pose
        (x, y, z), axes = self.sim.grasp_frame()
        return float(x), float(y), float(z), math.atan2(axes[1, 0], axes[0, 0])

    def _distance(self, target: Sequence[float]) -> float:
        return float(np.linalg.norm(np.subtract(target, self.sim.gripper_position)))

    def _solutions(self, x: float, y: float, z: float, yaw: float) -> list[Joints]:
        found = self.mount.solutions(x, y, z, yaw)
        if not found:
            raise WorkspaceError(
                f"target (x={x:.4f}, y={y:.4f}, z={z:.4f}, yaw={yaw:.3f}) has no inverse "
                f"kinematics solution for the {self.mount.name} at yaw or yaw + pi"
            )
        return found

    def _solution(self, x: float, y: float, z: float, yaw: float) -> np.ndarray:
        """Of the target's solutions, the one nearest the joints now from which the line
        straight down to the workspace's floor is continuous (a reach is followed by a
        descent along it); the nearest where none is."""
        ranked = by_distance(self._solutions(x, y, z, yaw), self._joints())
        for q in ranked:
            if not isinstance(self._line(x, y, z, self.workspace.z[0], yaw, np.asarray(q)), str):
                return np.asarray(q)
        return np.asarray(ranked[0])

    def _line(
        self, x: float, y: float, z0: float, z1: float, yaw: float, start: np.ndarray
    ) -> np.ndarray | str:
        """The joint path [n, joints] of the vertical line from z0 to z1 from the joints
        `start`: the solution nearest the last at every `Motion.waypoint`; or why there is
        none (no solution, or a joint that would turn more than `Motion.jump` at once)."""
        n = max(1, math.ceil(abs(z1 - z0) / self.motion.waypoint))
        path = [np.asarray(start, dtype=float)]
        for z in np.linspace(z0, z1, n + 1)[1:]:
            found = self.mount.solutions(x, y, float(z), yaw)
            if not found:
                return f"there is no inverse kinematics solution at z={z:.4f}"
            q: np.ndarray = np.asarray(by_distance(found, path[-1])[0], dtype=float)
            turn = np.abs(q - path[-1])
            if turn.max() > self.motion.jump:
                joint = self.sim.servos[int(turn.argmax())]
                return f"{joint} would turn {turn.max():.2f} rad at once at z={z:.4f}"
            path.append(q)
        return np.array(path)

    def _linear(self, x: float, y: float, z0: float, z1: float, yaw: float) -> None:
        """A vertical move of the grasp point from z0 to z1 at the commanded (x, y), planned
        whole, then driven along the line the last reach's positioning error put it on."""
        self.workspace.check(x, y, z1)
        ex, ey = x + self._error[0], y + self._error[1]
        path = self._line(ex, ey, z0, z1, yaw, self._joints())
        if isinstance(path, str):
            raise WorkspaceError(
                f"the {self.mount.name} cannot move straight from z={z0:.4f} to z={z1:.4f} "
                f"at (x={ex:.4f}, y={ey:.4f}, yaw={yaw:.3f}): {path}"
            )
        self._drive(path, distance=abs(z1 - z0))
        self._arrived((x, y, z1, yaw), self._error)

    # -- driving the servos --

    def _drive(self, path: np.ndarray, distance: float = 0.0) -> None:
        """Streams the joint path [n, joints] to the servos, eased in and out, then waits
        for the joints to settle at its end; ArmError on a stall or no settling."""
        m, sim = self.motion, self.sim
        turns = np.abs(np.diff(path, axis=0)) / self._speeds
        legs = np.maximum(turns.max(axis=1), 0.0)
        total = max(float(legs.sum()), distance / sim.config.speed, m.tick)
        # the legs stretched to the whole move's time, then eased: zero speed at both ends
        clock = np.concatenate([[0.0], np.cumsum(legs)])
        clock = clock / clock[-1] if clock[-1] > 0 else np.linspace(0.0, 1.0, len(path))
        gripper = sim.joint_targets()[-1]
        for k in range(1, math.ceil(total / m.tick) + 1):
            f = min(k * m.tick / total, 1.0)
            s = 3 * f**2 - 2 * f**3
            target = np.array([np.interp(s, clock, path[:, j]) for j in range(path.shape[1])])
            sim.set_joint_targets([*target, gripper])
            sim.step(m.tick)
            lag = np.abs(self._joints() - target)
            if lag.max() > m.stall:
                self._pose = None
                raise ArmError(self._stuck("stalled", lag, target))
        self._settle(path[-1])

    def _settle(self, goal: np.ndarray) -> None:
        m = self.motion
        for _ in range(math.ceil(m.settle_timeout / m.tick)):
            lag = np.abs(self._joints() - goal)
            still = np.abs(self.sim.joint_velocities()[:-1]).max() < m.settle_speed
            if lag.max() < m.settle_tolerance and still:
                return
            self.sim.step(m.tick)
        self._pose = None
        raise ArmError(self._stuck(f"did not settle within {m.settle_timeout} s", lag, goal))

    def _stuck(self, what: str, lag: np.ndarray, target: np.ndarray) -> str:
        joint = int(lag.argmax())
        name = self.sim.servos[joint]
        return (
            f"the {self.mount.name} {what}: {name} is {lag[joint]:.3f} rad from its target "
            f"{target[joint]:.3f} (a link against something it cannot move?)"
        )

    def _arrived(self, pose: tuple[float, float, float, float], error: tuple[float, float]) -> None:
        """The honest read-back: the grasp point where the move was to put it (the commanded
        `pose` off by the positioning `error`), which then becomes where the arm is."""
        x, y, z, _ = pose
        want = np.array([x + error[0], y + error[1], z])
        got = self.sim.gripper_position
        off = float(np.linalg.norm(got - want))
        if off > self.motion.pose_tolerance:
            self._pose = None
            raise ArmError(
                f"the {self.mount.name} settled with its grasp point at ({got[0]:.4f}, "
                f"{got[1]:.4f}, {got[2]:.4f}), {1000 * off:.1f} mm from the target "
                f"({want[0]:.4f}, {want[1]:.4f}, {want[2]:.4f})"
            )
        self._pose, self._error = pose, error

    def _gripper(self, gap: float) -> float:
        """Drives the fingers towards `gap` until they stop; returns the gap they stopped at."""
        m, sim = self.motion, self.sim
        sim.set_joint_targets({"gripper": gap})
        for k in range(math.ceil(m.gripper_timeout / m.tick)):
            sim.step(m.tick)
            if k * m.tick > 0.05 and abs(sim.joint_velocities()[-1]) < 0.001:
                break
        return sim.finger_gap()
