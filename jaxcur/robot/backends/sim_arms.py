"""The stand-in's articulated arms: where a Katana 6M180 or an SO-101 stands on its table,
what it reaches from there, and the joint paths of its moves, from its kinematics alone.

`SimConfig.arm` picks one (`ARMS`); "ideal" is the mocap gripper with its weld, which has no
mount. A mount (`MOUNTS`) gives the arm's MJCF at its base pose (`kinematics.mjcf`) and what
it stands on; its play area and workspace box, reached at every height the loop uses and
every yaw or yaw + pi, along continuous vertical lines (tests/robot/backends/
test_sim_arms.py); its park pose (joint angles that leave the play area in the camera's
view); how wide its fingers open; and `solutions`, its IK in table coordinates.
`reach_solution` and `vertical_path` plan the moves `sim_articulated.ArticulatedSimArm`
drives; `clearance` is what the safety monitor must add around its fingers (`Rig.clearance`).
Nothing here imports MuJoCo, so `rigs` reads the play areas without it.

* **Katana 6M180**: KNI's IK (`kinematics.katana`) through the adapter's own table frame
  (`backends.katana.table_to_arm`, `BasePose`), its gripper tilted as the adapter tilts it,
  over the paper's play area (|x| <= 0.14, |y| <= 0.10 m). Not at configs/robot/katana.yaml's
  pose (0.18 m behind the play area's centre, on the table, tilted 17 degrees): from there
  every point is reached, but over much of the play area no IK branch runs continuously
  from the travel height down to the floor. 0.21 m behind, on a 0.0985 m riser (KNI's origin
  0.30 m up), tilted 11 degrees, every vertical line is continuous.
* **SO-101**: top-down (`kinematics.so101`), its pan axis 0.16 m behind the play area's
  centre, facing it, on a 0.10 m riser. Straight down it reaches nothing higher than about
  0.09 m above its base plate, and the loop carries blocks at the travel height
  (`MotorConfig.travel_height`, 0.12 m, above a 3-stack with a block in hand); on the riser
  every height from 0.01 to 0.12 m is reached over |x| <= 0.13, |y| <= 0.06 m, the widest
  such area found for a base outside it.

Each arm's play area lies a block (25 mm) inside its workspace box: a tower's top places up
to about half a block and a feature shift beyond its centre, and a tower at the box's edge
had most placements on it vetoed (docs/results.md, "Does the robot play the engine's
game?"); the teacher (`sim_rig.tidy`) lays back a block left nearer the edge.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import ClassVar, Protocol

import numpy as np

from jaxcur.robot.backends.katana import BasePose, table_to_arm
from jaxcur.robot.geometry import (
    BLOCK_SIZE,
    BOARD_POSITIONS,
    FINGER,
    FINGER_X,
    to_base,
)
from jaxcur.robot.kinematics import katana, mjcf, so101
from jaxcur.robot.seams import Workspace

ARMS = ("ideal", "katana", "so101")  # `SimConfig.arm`: the mocap gripper, or a real arm's model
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
    def open_gap(self) -> float:
        """m between the open fingers (of `mjcf.GAP_MAX`), wide enough that the fingers,
        tilted as the arm holds them, straddle a block with room for the safety monitor's
        nudge and the arm's stray."""
        ...

    @property
    def tilt(self) -> float:
        """rad the gripper leans from straight down."""
        ...

    @property
    def deviation(self) -> float:
        """m the grasp point strays at most from the line of a move (its joints lag their
        targets), measured: tests/robot/backends/test_sim_arms.py."""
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


def reach(mount: Mount) -> float:
    """m the open pads (2 FINGER[0] thick) reach out along the closing axis beyond the
    fingers the safety monitor models, the ideal gripper's (`geometry.FINGER_X`), at the
    grasp point's height, where they straddle a block's centre. A leaning gripper's pads
    reach farther out above it (`FINGER_Z + FINGER[2]` sin `tilt` at their top, 3.8 mm for
    the Katana): counting that too jams the loop (docs/robot.md, "Articulated arms")."""
    outer = mount.open_gap / 2 + 2 * FINGER[0]
    return outer * math.cos(mount.tilt) - (FINGER_X + FINGER[0])


def clearance(mount: Mount) -> float:
    """m the arm needs around each finger beyond the safety monitor's margin
    (`SafetyMonitor`'s `clearance`): its open pads' `reach` and how far it strays from a
    line, so that the monitor's margin stays a margin."""
    return reach(mount) + mount.deviation


def by_distance(found: Sequence[Joints], current: Sequence[float] | np.ndarray) -> list[Joints]:
    """The solutions of `found`, nearest `current` (in joint space) first."""
    return sorted(found, key=lambda q: sum((a - b) ** 2 for a, b in zip(q, current, strict=True)))


def _riser(x: float, y: float, height: float, half: float) -> str:
    """A grey box `height` tall, `2 half` square, centred under (x, y): what a base stands on."""
    return (
        f'<geom name="riser" type="box" size="{half:.10g} {half:.10g} {height / 2:.10g}" '
        f'pos="{x:.10g} {y:.10g} {height / 2:.10g}" rgba="0.45 0.45 0.47 1" material="matte"/>'
    )


KATANA_BASE = BasePose(0.0, -0.21, 0.30, 0.0)
KATANA_WORKSPACE = Workspace(x=(-0.15, 0.15), y=(-0.11, 0.11), z=(0.01, 0.12))
SO101_WORKSPACE = Workspace(x=(-0.14, 0.14), y=(-0.07, 0.07), z=(0.01, 0.12))


@dataclasses.dataclass(frozen=True)
class KatanaMount:
    """The Katana 6M180 on a riser 0.21 m behind the play area's centre, its gripper tilted
    as the adapter's (`KatanaConfig.pitch`, here 11 degrees). KNI's IK may tilt it towards
    the arm or away from it; `solutions` gives those at `yaw` and at `yaw + pi` together
    (the adapter tries yaw + pi only where yaw has none; the planner weighs both, so the
    wrist turns the least). The park pose folds the arm over its base, the base turned half
    round: the IK branch the descents run on (`reach_solution` keeps to it)."""

    name: ClassVar[str] = "katana"
    base: BasePose = KATANA_BASE  # KNI's origin, table m
    pitch: float = 2.95  # theta of KNI's TPos: 11 degrees from straight down
    # a block inside the workspace (`sim_rig.tidy`): the paper's play area less 15 mm a side
    play_area: tuple[float, float] = (0.125, 0.085)
    workspace: Workspace = KATANA_WORKSPACE
    park: Joints = (4.71, 2.0, 1.0, 4.7, 3.14)
    # wide open: leaning 11 degrees the pads come 2.3 mm nearer the block at its top edge
    open_gap: float = mjcf.GAP_MAX
    deviation: float = 0.0015
    boards: tuple[tuple[float, float], ...] = BOARD_POSITIONS

    @property
    def tilt(self) -> float:
        return math.pi - self.pitch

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
    """The SO-101 on a riser, facing the play area, its gripper straight down; parked
    upright over its base."""

    name: ClassVar[str] = "so101"
    pan_axis: tuple[float, float] = (0.0, -0.16)  # where its pan axis stands, table m
    heading: float = math.pi / 2  # its base x axis (forward at zero pan) on the table
    riser: float = 0.10  # m, the box its base plate stands on
    play_area: tuple[float, float] = (0.115, 0.045)  # a block inside the workspace (`tidy`)
    workspace: Workspace = SO101_WORKSPACE
    park: Joints = (0.0, -1.6, 0.3, 0.5, -1.52)
    open_gap: float = BLOCK_SIZE + 2 * 0.0045  # 4.5 mm a side: the nudge, the stray, 0.5 mm
    tilt: float = 0.0
    deviation: float = 0.001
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
        base = BasePose(*self._origin(), self.riser, self.heading)
        return list(so101.solutions(*to_base(x, y, z, yaw, base)))


MOUNTS: dict[str, Mount] = {"katana": KatanaMount(), "so101": SO101Mount()}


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


MOTION = Motion()


# --- planning: the joint paths of the arm's moves, from its kinematics alone ------------------


def reach_solution(
    mount: Mount,
    x: float,
    y: float,
    z: float,
    yaw: float,
    current: np.ndarray,
    motion: Motion = MOTION,
) -> np.ndarray | None:
    """The joints a reach to (x, y, z, yaw) goes to: of the target's solutions, the one
    nearest `current` from which the line straight down to the workspace's floor is
    continuous (`vertical_path`: a pick or a place goes down it next); the nearest where
    none is; None where the target has no solution."""
    ranked = by_distance(mount.solutions(x, y, z, yaw), current)
    for q in ranked:
        start = np.asarray(q, dtype=float)
        if not isinstance(
            vertical_path(mount, x, y, z, mount.workspace.z[0], yaw, start, motion), str
        ):
            return start
    return np.asarray(ranked[0], dtype=float) if ranked else None


def vertical_path(
    mount: Mount,
    x: float,
    y: float,
    z0: float,
    z1: float,
    yaw: float,
    start: np.ndarray,
    motion: Motion = MOTION,
) -> np.ndarray | str:
    """The joint path [n, joints] of the grasp point's vertical line from z0 to z1 at (x, y)
    and `yaw`, from the joints `start`: at every `motion.waypoint` the solution nearest the
    last; or why there is none (a height with no solution, or a joint that would turn more
    than `motion.jump` at once: the arm would have to change its configuration midway)."""
    n = max(1, math.ceil(abs(z1 - z0) / motion.waypoint))
    path = [np.asarray(start, dtype=float)]
    for z in np.linspace(z0, z1, n + 1)[1:]:
        found = mount.solutions(x, y, float(z), yaw)
        if not found:
            return f"there is no inverse kinematics solution at z={z:.4f}"
        q: np.ndarray = np.asarray(by_distance(found, path[-1])[0], dtype=float)
        turn = np.abs(q - path[-1])
        if turn.max() > motion.jump:
            joint = mount.model().joints[int(turn.argmax())]
            return f"{joint} would turn {turn.max():.2f} rad at once at z={z:.4f}"
        path.append(q)
    return np.array(path)
