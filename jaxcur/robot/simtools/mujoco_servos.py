"""Physics behind the fake bus's servos: an SO-101 in MuJoCo answering as six STS3215s, so
the real arm backend can be run, hardware in the loop, with no hardware.

`MujocoServos(driver, calibration)` holds one `fake_feetech.ServoModel` per servo
(`servos`: id -> model, for `FakeFeetechBus(servos.servos, calibration=...)`), all driving
one simulated arm through `driver`: any object with the three methods of `JointDriver`.
Its arrays hold the position servos of `kinematics.mjcf.so101()` in its actuator order: the
five joints in radians (`so101.JOINTS`), then the gripper's gap between the fingers in
metres.

- `set_joint_targets(targets)`: the servos' targets, an array [6].
- `joint_positions() -> array [6]`: the same quantities as they are now.
- `step(seconds)`: advances the physics by `seconds`, a whole number of `timestep`s.

A goal written to a servo (ticks, as the bus carries them) becomes its actuator's target:
radians through the calibration (`feetech_calibration.ticks_to_radians`) for a joint, the
per cent of its range (`ticks_to_percent`) times `open_gap` for the gripper. A read of
Present_Position converts the actuator's quantity back. The physics runs in wall-clock
time: before each call the driver is stepped by the whole timesteps that `clock` says have
passed since the last, so a joint moves while the bus is polled, as a real servo moves
between reads.

Speed. Like an STS3215, each servo runs to its goal at its Goal_Velocity (ticks/s, 0: as fast
as it can): its actuator's target moves towards the goal at that speed, `chunk` seconds at a
time, and the position servo follows it. Acceleration is not modelled: the target starts and
stops at full speed.

Torque. The protocol sets targets only, so a servo without torque has its target follow its
position: it stops where it is instead of going limp, and a goal written meanwhile is
driven to when torque comes on, as on a real servo. Present_Velocity is the change of
position over the last step; Present_Load reads 0, since the protocol reads no forces (the
arm backend judges a grasp from positions).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Iterator
from typing import Protocol

import numpy as np

from jaxcur.robot.backends.feetech_calibration import (
    RESOLUTION,
    SO101_FOLLOWER_MOTORS,
    TICKS_PER_TURN,
    Calibration,
    ticks_to_percent,
    ticks_to_radians,
)
from jaxcur.robot.kinematics.mjcf import GAP_MAX

__all__ = ["JointDriver", "MujocoServos"]

GRIPPER = len(SO101_FOLLOWER_MOTORS) - 1  # the gripper's index: the last actuator


class JointDriver(Protocol):
    """A simulated SO-101's position servos: five joints (rad), then the fingers' gap (m)."""

    def set_joint_targets(self, targets: np.ndarray) -> None:
        """The servos' targets, [6]."""
        ...

    def joint_positions(self) -> np.ndarray:
        """The servos' quantities now, [6]."""
        ...

    def step(self, seconds: float) -> None:
        """Advances the physics by `seconds` (a whole number of its timesteps)."""
        ...


class MujocoServos:
    """The six servos of an SO-101 (by the calibration's ids) on one `JointDriver`.

    `open_gap` is the gap (m) at 100 % of the gripper's calibrated range, 0 at 0 %;
    `timestep` the physics' (s); `clock` the wall clock the physics keeps up with.
    """

    def __init__(
        self,
        driver: JointDriver,
        calibration: Calibration,
        *,
        open_gap: float = GAP_MAX,
        timestep: float = 0.001,
        chunk: float = 0.005,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.driver, self.open_gap, self.timestep = driver, open_gap, timestep
        self._chunk = max(1, round(chunk / timestep))  # timesteps between target updates
        self._motors = [calibration[name] for name in SO101_FOLLOWER_MOTORS]
        self._clock = clock
        self._lock = threading.Lock()
        self._positions = np.array(driver.joint_positions(), dtype=float)  # [6]
        self._targets = self._positions.copy()  # [6] the goals, in the driver's units
        self._setpoints = self._positions.copy()  # [6] the actuators' targets, on the way
        self._speeds = np.full(len(self._motors), np.inf)  # [6] units/s; inf: top speed
        self._velocities = np.zeros(len(self._motors))  # [6] units/s over the last step
        self._enabled = np.zeros(len(self._motors), dtype=bool)  # [6]
        self._time = clock()
        self.servos = {motor.id: _Servo(self, k) for k, motor in enumerate(self._motors)}

    def advance(self) -> None:
        """Steps the physics up to now (whole timesteps); the servos' calls do this first."""
        with self._lock:
            self._advance()

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        """The physics stepped up to now, then held still while the block runs (a frame
        rendered, a block moved by hand): the servos' calls wait for it. Physics time the
        block spends stepping itself (a settle) is its own; wall time spent in it is stepped
        at the next call, the servos holding their goals."""
        with self._lock:
            self._advance()
            yield
            self.driver.set_joint_targets(self._setpoints)
            self._positions = np.array(self.driver.joint_positions(), dtype=float)

    def _advance(self) -> None:
        # whole timesteps; 1e-9 for a sum of float timesteps that falls a hair short
        steps = math.floor((self._clock() - self._time) / self.timestep + 1e-9)
        if steps < 1:
            return
        seconds = steps * self.timestep
        before = self._positions
        while steps > 0:  # the targets move on at each servo's speed, a chunk at a time
            n = min(steps, self._chunk)
            dt = n * self.timestep
            goals = np.where(self._enabled, self._targets, self._positions)
            room = self._speeds * dt
            self._setpoints = np.where(
                self._enabled,
                self._setpoints + np.clip(goals - self._setpoints, -room, room),
                goals,
            )
            self.driver.set_joint_targets(self._setpoints)
            self.driver.step(dt)
            self._positions = np.array(self.driver.joint_positions(), dtype=float)
            steps -= n
        self._velocities = (self._positions - before) / seconds
        self._time += seconds

    # -- units --

    def _ticks_per_unit(self, k: int) -> float:
        motor = self._motors[k]
        if k == GRIPPER:
            share = (motor.range_max - motor.range_min) / self.open_gap
            return -share if motor.drive_mode else share
        return motor.sign * TICKS_PER_TURN / (2 * math.pi)

    def _from_ticks(self, k: int, ticks: int) -> float:
        motor = self._motors[k]
        if k == GRIPPER:
            return ticks_to_percent(ticks, motor) / 100 * self.open_gap
        return ticks_to_radians(ticks, motor)

    def _to_ticks(self, k: int, value: float) -> int:
        zero = self._from_ticks(k, 0)  # the quantity at tick 0: ticks are linear in it
        return min(max(round((value - zero) * self._ticks_per_unit(k)), 0), RESOLUTION - 1)

    # -- what the servos are asked, each after the physics has caught up --

    def torque(self, k: int, enabled: bool) -> None:
        """Servo `k` (0-5, bus order) drives to its goal, or holds where it is."""
        with self._lock:
            self._advance()
            self._enabled[k] = enabled

    def write_goal(self, k: int, ticks: int) -> None:
        with self._lock:
            self._advance()
            self._targets[k] = self._from_ticks(k, ticks)

    def write_speed(self, k: int, ticks_per_s: int) -> None:
        """Servo `k`'s Goal_Velocity: it runs to its goals at that speed (0: top speed)."""
        with self._lock:
            self._advance()
            rate = abs(ticks_per_s / self._ticks_per_unit(k))
            self._speeds[k] = rate if ticks_per_s else np.inf

    def present_position(self, k: int) -> int:
        with self._lock:
            self._advance()
            return self._to_ticks(k, self._positions[k])

    def present_velocity(self, k: int) -> int:
        with self._lock:
            self._advance()
            return round(self._velocities[k] * self._ticks_per_unit(k))


class _Servo:
    """One servo of `MujocoServos`, as the fake bus's `ServoModel`."""

    def __init__(self, servos: MujocoServos, index: int) -> None:
        self._servos, self._index = servos, index

    def torque(self, enabled: bool) -> None:
        self._servos.torque(self._index, enabled)

    def write_goal(self, ticks: int) -> None:
        self._servos.write_goal(self._index, ticks)

    def write_speed(self, ticks_per_s: int) -> None:
        self._servos.write_speed(self._index, ticks_per_s)

    def present_position(self) -> int:
        return self._servos.present_position(self._index)

    def present_velocity(self) -> int:
        return self._servos.present_velocity(self._index)

    def present_load(self) -> int:
        return 0
