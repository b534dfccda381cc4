"""LeRobot's calibration of Feetech servos: the file `lerobot-calibrate` writes, ticks <->
radians, and the calibration registers each servo holds.

The file. For an SO-101 follower, `lerobot-calibrate --robot.type=so101_follower
--robot.id=NAME` writes `$HF_LEROBOT_CALIBRATION/robots/so101_follower/NAME.json`. The
variable defaults to `~/.cache/huggingface/lerobot/calibration` (LeRobot
`src/lerobot/utils/constants.py`). The file is `draccus.dump(calibration, f, indent=4)` of
a `dict[str, MotorCalibration]` (`src/lerobot/robots/robot.py`, `_save_calibration`): one
object per motor name, with the fields of LeRobot's `MotorCalibration`
(`src/lerobot/motors/motors_bus.py`):

    {
        "shoulder_pan": {
            "id": 1,
            "drive_mode": 0,
            "homing_offset": -1470,
            "range_min": 758,
            "range_max": 3292
        },
        ...
    }

The SO-101's motors are named and numbered as in `SO101_FOLLOWER_MOTORS`
(`src/lerobot/robots/so101_follower/so101_follower.py`). There, `calibrate()` writes
drive_mode 0 for every motor. It sets each homing offset so that the middle pose reads half
a turn (`set_half_turn_homings`), and records each range as the joints are moved by hand.

The conversion. A servo reports Present_Position = actual position - Homing_Offset
(LeRobot `motors/feetech/feetech.py`, `_get_half_turn_homings`), and LeRobot writes the
file's offsets and ranges into each servo's EEPROM (`write_calibration`). So the ticks the
bus reads already carry the offset, and an angle is measured from the middle of the range:
`(ticks - (range_min + range_max) / 2) * 2 pi / 4095`. This is LeRobot's DEGREES mode in
radians (`_normalize`, `_unnormalize`), 4095 (the resolution less one) included, so an
angle here is LeRobot's degrees times pi / 180. Two differences: drive_mode 1 turns the
direction, as LeRobot's range modes do (its degrees mode ignores drive_mode, so the two
agree on the files `lerobot-calibrate` writes); and ticks are rounded, where LeRobot
truncates, so ticks -> radians -> ticks is exact. The conversion holds only on servos that
hold the file's calibration: `read_calibration(bus, calibration) == calibration`.

The gripper. LeRobot's so101_follower reads its gripper in `MotorNormMode.RANGE_0_100`:
0 at range_min, 100 at range_max, the other way round with drive_mode 1 (`_normalize`);
`ticks_to_percent` and `percent_to_ticks` are that mode, rounded to the nearest tick.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from jaxcur.core.checks import ConfigError, fail, is_int
from jaxcur.io.files import write_atomic
from jaxcur.robot.backends.feetech import (
    HOMING_OFFSET,
    LOCK,
    MAX_ID,
    MAX_POSITION_LIMIT,
    MIN_POSITION_LIMIT,
    TORQUE_ENABLE,
    BusError,
    FeetechBus,
)

__all__ = [
    "RESOLUTION",
    "SO101_FOLLOWER_MOTORS",
    "Calibration",
    "MotorCalibration",
    "load_calibration",
    "percent_to_ticks",
    "radians_to_ticks",
    "read_calibration",
    "save_calibration",
    "ticks_to_percent",
    "ticks_to_radians",
    "write_calibration",
]

RESOLUTION = 4096  # ticks per turn of an STS3215 (LeRobot's MODEL_RESOLUTION)
TICKS_PER_TURN = RESOLUTION - 1  # what LeRobot's DEGREES mode divides a turn into
MAX_OFFSET = HOMING_OFFSET.bounds[1]  # Homing_Offset is sign-magnitude: +-2047
FIELDS = ("id", "drive_mode", "homing_offset", "range_min", "range_max")
SO101_FOLLOWER_MOTORS = {
    "shoulder_pan": 1,
    "shoulder_lift": 2,
    "elbow_flex": 3,
    "wrist_flex": 4,
    "wrist_roll": 5,
    "gripper": 6,
}


@dataclasses.dataclass(frozen=True)
class MotorCalibration:
    """One motor's calibration, as LeRobot's `MotorCalibration`; checked when built."""

    id: int  # the servo's id on the bus
    drive_mode: int  # 0, or 1: the joint turns the other way
    homing_offset: int  # ticks, held by the servo (Present_Position = actual - offset)
    range_min: int  # ticks (after the offset): the joint's range of motion
    range_max: int

    def __post_init__(self) -> None:
        if not is_int(self.id) or not 0 <= self.id <= MAX_ID:
            fail("id", self.id, f"expected a servo id, an integer in [0, {MAX_ID}]")
        if self.drive_mode not in (0, 1) or not is_int(self.drive_mode):
            fail("drive_mode", self.drive_mode, "expected 0 or 1")
        if not is_int(self.homing_offset) or abs(self.homing_offset) > MAX_OFFSET:
            fail(
                "homing_offset",
                self.homing_offset,
                f"expected an integer in [-{MAX_OFFSET}, {MAX_OFFSET}] (sign-magnitude, 11 bits)",
            )
        for key in ("range_min", "range_max"):
            value = getattr(self, key)
            if not is_int(value) or not 0 <= value < RESOLUTION:
                fail(key, value, f"expected ticks, an integer in [0, {RESOLUTION - 1}]")
        if not self.range_min < self.range_max:
            fail("range_max", self.range_max, f"expected more than range_min={self.range_min}")

    @property
    def middle(self) -> float:
        """The tick of angle 0, the middle of the range."""
        return (self.range_min + self.range_max) / 2

    @property
    def sign(self) -> int:
        return -1 if self.drive_mode else 1


Calibration = Mapping[str, MotorCalibration]  # motor name -> its calibration


# --- the file -----------------------------------------------------------------------------


def load_calibration(path: str | os.PathLike[str]) -> dict[str, MotorCalibration]:
    """Reads a calibration file of `lerobot-calibrate`; `ConfigError` naming the file, the
    motor and the bad key or value if it is not one."""

    def refuse(what: str) -> ConfigError:
        return ConfigError(f"{path}: {what}")

    try:
        raw = json.loads(Path(path).read_text())
    except OSError as error:
        raise refuse(f"cannot read it ({error.strerror or error})") from error
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise refuse(f"not JSON ({error})") from error
    if not isinstance(raw, dict) or not raw:
        raise refuse("expected an object of motor names, each an object of " + ", ".join(FIELDS))
    calibration: dict[str, MotorCalibration] = {}
    for name, fields in raw.items():
        if not isinstance(fields, dict):
            raise refuse(f"{name}={fields!r} is not allowed: expected an object of {FIELDS}")
        missing = [key for key in FIELDS if key not in fields]
        unknown = [key for key in fields if key not in FIELDS]
        if missing or unknown:
            said = [f"missing {missing}"] * bool(missing) + [f"unknown {unknown}"] * bool(unknown)
            raise refuse(f"{name}: {'; '.join(said)} (expected exactly {list(FIELDS)})")
        try:
            calibration[name] = MotorCalibration(**fields)
        except ConfigError as error:
            raise refuse(f"{name}.{error}") from error
    _check_ids(calibration, refuse)
    return calibration


def _check_ids(calibration: Calibration, refuse: Any) -> None:
    seen: dict[int, str] = {}
    for name, motor in calibration.items():
        if motor.id in seen:
            raise refuse(f"{name}.id={motor.id} is not allowed: {seen[motor.id]} has it too")
        seen[motor.id] = name


def save_calibration(calibration: Calibration, path: str | os.PathLike[str]) -> None:
    """Writes `calibration` as `lerobot-calibrate` does (JSON, indent 4), atomically."""
    _check_ids(calibration, lambda what: ConfigError(f"{path}: {what}"))
    data = {name: dataclasses.asdict(motor) for name, motor in calibration.items()}
    write_atomic(path, lambda tmp: tmp.write_text(json.dumps(data, indent=4)))


# --- ticks <-> radians --------------------------------------------------------------------


def ticks_to_radians(ticks: int, motor: MotorCalibration) -> float:
    """A position the servo reports -> the joint angle, 0 in the middle of its range."""
    return motor.sign * (ticks - motor.middle) * 2 * math.pi / TICKS_PER_TURN


def radians_to_ticks(angle: float, motor: MotorCalibration) -> int:
    """A joint angle -> the goal position to send, the nearest tick; ValueError naming
    the servo and its range in radians if the angle lies outside the range."""
    ticks = (
        round(motor.sign * angle * TICKS_PER_TURN / (2 * math.pi) + motor.middle)
        if math.isfinite(angle)
        else None
    )
    if ticks is None or not motor.range_min <= ticks <= motor.range_max:
        low, high = sorted(ticks_to_radians(t, motor) for t in (motor.range_min, motor.range_max))
        raise ValueError(
            f"servo {motor.id}: {angle!r} rad is outside its calibrated range "
            f"[{low:.4f}, {high:.4f}] rad"
        )
    return ticks


def ticks_to_percent(ticks: int, motor: MotorCalibration) -> float:
    """A position the servo reports -> LeRobot's RANGE_0_100 (the gripper's unit): 0 at
    range_min, 100 at range_max (reversed by drive_mode 1); outside [0, 100] beyond them."""
    percent = (ticks - motor.range_min) * 100 / (motor.range_max - motor.range_min)
    return 100 - percent if motor.drive_mode else percent


def percent_to_ticks(percent: float, motor: MotorCalibration) -> int:
    """A position in LeRobot's RANGE_0_100 -> the goal position to send, the nearest tick;
    ValueError naming the servo outside [0, 100]."""
    if not (math.isfinite(percent) and 0 <= percent <= 100):
        raise ValueError(f"servo {motor.id}: {percent!r} % is outside [0, 100] of its range")
    share = (100 - percent if motor.drive_mode else percent) / 100
    return round(motor.range_min + share * (motor.range_max - motor.range_min))


# --- the servos' copy ---------------------------------------------------------------------


def read_calibration(bus: FeetechBus, calibration: Calibration) -> dict[str, MotorCalibration]:
    """What the servos of `calibration` hold: each motor with the homing offset and range
    read from its servo (the drive mode is the file's: a servo does not hold one). A servo
    holds the file's calibration when the two are equal."""
    held = {}
    for name, motor in calibration.items():
        values = {
            "homing_offset": bus.read(motor.id, HOMING_OFFSET),
            "range_min": bus.read(motor.id, MIN_POSITION_LIMIT),
            "range_max": bus.read(motor.id, MAX_POSITION_LIMIT),
        }
        try:
            held[name] = dataclasses.replace(motor, **values)
        except ConfigError as error:
            raise BusError(f"servo {motor.id} ({name}) holds no calibration: {error}") from error
    return held


def write_calibration(bus: FeetechBus, calibration: Calibration) -> None:
    """Writes each motor's homing offset and range into its servo's EEPROM, as LeRobot's
    `write_calibration` does. Each servo's torque is switched off first (its position
    reference changes): an arm then sags, so support it. Torque stays off."""
    for motor in calibration.values():
        bus.write(motor.id, TORQUE_ENABLE, 0)
        bus.write(motor.id, LOCK, 0)
        bus.write(motor.id, HOMING_OFFSET, motor.homing_offset)
        bus.write(motor.id, MIN_POSITION_LIMIT, motor.range_min)
        bus.write(motor.id, MAX_POSITION_LIMIT, motor.range_max)
        bus.write(motor.id, LOCK, 1)
