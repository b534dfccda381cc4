"""The `Arm` seam on the stand-in's articulated arm (`SimConfig.arm`: katana or so101),
driven servo by servo through the `Sim`'s servo API, as a driver drives a real arm.

The moves are planned from the arm's kinematics alone (`sim_arms`: its mount, IK and
`vertical_path`), then streamed to the position servos and stepped through MuJoCo until the
joints settle. Failures go the hardware's ways: a target out of reach is a `WorkspaceError`
before anything moves, a move that stalls or does not settle an `ArmError`, a grasp that
closes on nothing returns False. Nothing here imports MuJoCo.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from jaxcur.robot.backends.sim_arms import MOTION, Motion, reach_solution, vertical_path
from jaxcur.robot.seams import ArmError, WorkspaceError

if TYPE_CHECKING:  # built on a Sim, whose module imports MuJoCo
    from jaxcur.robot.backends.sim import Sim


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

    def __init__(self, sim: Sim, seed: int = 0, motion: Motion = MOTION) -> None:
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
        q = reach_solution(self.mount, ex, ey, z, yaw, self._joints(), self.motion)
        if q is None:
            raise WorkspaceError(
                f"target (x={ex:.4f}, y={ey:.4f}, z={z:.4f}, yaw={yaw:.3f}) has no inverse "
                f"kinematics solution for the {self.mount.name} at yaw or yaw + pi"
            )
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
                self._gripper(self.mount.open_gap)
        finally:
            self.sim.set_pad_contacts(True)
        self.holding = not slip and gap > self.motion.held_gap
        return self.holding

    def release(self) -> None:
        self._gripper(self.mount.open_gap)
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

    def _linear(self, x: float, y: float, z0: float, z1: float, yaw: float) -> None:
        """A vertical move of the grasp point from z0 to z1 at the commanded (x, y), planned
        whole, then driven along the line the last reach's positioning error put it on."""
        self.workspace.check(x, y, z1)
        ex, ey = x + self._error[0], y + self._error[1]
        path = vertical_path(self.mount, ex, ey, z0, z1, yaw, self._joints(), self.motion)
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
        legs = turns.max(axis=1)  # s each leg takes its slowest joint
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
