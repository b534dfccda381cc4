"""LeRobot's calibration file: read and written as `lerobot-calibrate` writes it, refused
with the bad key named; ticks <-> radians as LeRobot's degrees mode; and the copy each
servo holds, over the fake bus."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from jaxcur.core.checks import ConfigError
from jaxcur.robot.backends.feetech import TORQUE_ENABLE, FeetechBus
from jaxcur.robot.backends.feetech_calibration import (
    SO101_FOLLOWER_MOTORS,
    MotorCalibration,
    load_calibration,
    percent_to_ticks,
    radians_to_ticks,
    read_calibration,
    save_calibration,
    ticks_to_percent,
    ticks_to_radians,
    write_calibration,
)
from jaxcur.robot.simtools.fake_feetech import FakeFeetechBus, so101_servos

# An SO-101 follower's file as `lerobot-calibrate` writes it (draccus.dump, indent=4)
LEROBOT_FILE = """{
    "shoulder_pan": {
        "id": 1,
        "drive_mode": 0,
        "homing_offset": -1470,
        "range_min": 758,
        "range_max": 3292
    },
    "shoulder_lift": {
        "id": 2,
        "drive_mode": 0,
        "homing_offset": 1093,
        "range_min": 811,
        "range_max": 3226
    },
    "elbow_flex": {
        "id": 3,
        "drive_mode": 0,
        "homing_offset": -1150,
        "range_min": 869,
        "range_max": 3096
    },
    "wrist_flex": {
        "id": 4,
        "drive_mode": 0,
        "homing_offset": 1306,
        "range_min": 826,
        "range_max": 3222
    },
    "wrist_roll": {
        "id": 5,
        "drive_mode": 0,
        "homing_offset": -1006,
        "range_min": 0,
        "range_max": 4095
    },
    "gripper": {
        "id": 6,
        "drive_mode": 0,
        "homing_offset": 1186,
        "range_min": 2016,
        "range_max": 3446
    }
}"""

PAN = MotorCalibration(id=1, drive_mode=0, homing_offset=-1470, range_min=758, range_max=3292)


@pytest.fixture
def lerobot_file(tmp_path):
    path = tmp_path / "my_follower.json"
    path.write_text(LEROBOT_FILE)
    return path


def test_reads_the_file_lerobot_calibrate_writes(lerobot_file):
    calibration = load_calibration(lerobot_file)
    assert {name: m.id for name, m in calibration.items()} == SO101_FOLLOWER_MOTORS
    assert calibration["shoulder_pan"] == PAN
    assert calibration["gripper"].range_min == 2016


def test_writes_it_back_as_it_was(lerobot_file, tmp_path):
    again = tmp_path / "again.json"
    save_calibration(load_calibration(lerobot_file), again)
    assert again.read_text() == LEROBOT_FILE  # the same bytes: key order, indent 4
    assert load_calibration(again) == load_calibration(lerobot_file)


def edited(lerobot_file, change):
    raw = json.loads(LEROBOT_FILE)
    change(raw)
    lerobot_file.write_text(json.dumps(raw))
    return lerobot_file


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda r: r["gripper"].pop("range_max"), r"gripper: missing \['range_max'\]"),
        (lambda r: r["gripper"].update(norm_mode=1), r"gripper: unknown \['norm_mode'\]"),
        (
            lambda r: r["elbow_flex"].update(range_min=5000),
            r"elbow_flex\.range_min=5000 is not allowed: expected ticks, an integer in \[0, 4095\]",
        ),
        (
            lambda r: r["elbow_flex"].update(range_min=3096),
            r"elbow_flex\.range_max=3096 is not allowed: expected more than range_min=3096",
        ),
        (lambda r: r["wrist_roll"].update(drive_mode=2), r"wrist_roll\.drive_mode=2 "),
        (lambda r: r["wrist_roll"].update(drive_mode=True), r"wrist_roll\.drive_mode=True "),
        (
            lambda r: r["shoulder_pan"].update(homing_offset=-3000),
            r"shoulder_pan\.homing_offset=-3000 is not allowed: expected an integer in "
            r"\[-2047, 2047\]",
        ),
        (lambda r: r["shoulder_pan"].update(id=1.0), r"shoulder_pan\.id=1\.0 is not allowed"),
        (lambda r: r["shoulder_pan"].update(id=253), r"shoulder_pan\.id=253 is not allowed"),
        (lambda r: r["gripper"].update(id=1), r"gripper\.id=1 is not allowed: shoulder_pan has"),
        (lambda r: r.update(gripper=[6, 0, 0, 0, 1]), r"gripper=\[6, 0, 0, 0, 1\] is not allowed"),
    ],
)
def test_refuses_a_bad_file_naming_the_motor_and_key(lerobot_file, change, message):
    path = edited(lerobot_file, change)
    with pytest.raises(ConfigError, match=message) as raised:
        load_calibration(path)
    assert str(raised.value).startswith(f"{path}: ")


@pytest.mark.parametrize(
    ("text", "message"),
    [("{", "not JSON"), ("{}", "expected an object of motor names"), ("[1]", "expected an")],
)
def test_refuses_what_is_no_calibration_at_all(tmp_path, text, message):
    path = tmp_path / "calibration.json"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_calibration(path)
    with pytest.raises(ConfigError, match="cannot read it"):
        load_calibration(tmp_path / "missing.json")


def test_ticks_to_radians_is_lerobots_degrees_mode_in_radians():
    middle = (758 + 3292) / 2
    assert ticks_to_radians(2025, PAN) == 0.0  # the middle of the range
    for ticks in (758, 1000, 2048, 3292):
        lerobot_degrees = (ticks - middle) * 360 / 4095  # motors_bus.py `_normalize`
        assert ticks_to_radians(ticks, PAN) == pytest.approx(math.radians(lerobot_degrees))
    quarter = ticks_to_radians(2025 + 1024, PAN)  # a quarter turn, to within a tick
    assert quarter == pytest.approx(math.pi / 2, abs=2 * math.pi / 4095)


def test_ticks_round_trip_exactly_and_angles_to_half_a_tick():
    inverted = dataclasses.replace(PAN, drive_mode=1)
    for motor in (PAN, inverted):
        for ticks in range(motor.range_min, motor.range_max + 1):
            assert radians_to_ticks(ticks_to_radians(ticks, motor), motor) == ticks
        for angle in (-1.3, -0.2, 0.0, 0.77, 1.9):
            back = ticks_to_radians(radians_to_ticks(angle, motor), motor)
            assert abs(back - angle) <= math.pi / 4095
    assert ticks_to_radians(1000, inverted) == -ticks_to_radians(1000, PAN)  # drive mode 1
    assert radians_to_ticks(0.5, inverted) == round(2025 - 0.5 * 4095 / (2 * math.pi))


def test_an_angle_outside_the_range_is_refused():
    low, high = ticks_to_radians(758, PAN), ticks_to_radians(3292, PAN)
    assert radians_to_ticks(low, PAN) == 758 and radians_to_ticks(high, PAN) == 3292
    for angle in (high + 0.01, low - 0.01, math.nan, math.inf):
        with pytest.raises(ValueError, match=r"servo 1: .* rad is outside .*\[-1\.94"):
            radians_to_ticks(angle, PAN)


def test_the_gripper_reads_in_per_cent_as_lerobots_range_0_100(lerobot_file):
    gripper = load_calibration(lerobot_file)["gripper"]  # range 2016-3446
    inverted = dataclasses.replace(gripper, drive_mode=1)
    for ticks in (2016, 2500, 2731, 3446):
        lerobot = (ticks - 2016) / (3446 - 2016) * 100  # motors_bus.py `_normalize`
        assert ticks_to_percent(ticks, gripper) == pytest.approx(lerobot)
        assert ticks_to_percent(ticks, inverted) == pytest.approx(100 - lerobot)
    assert percent_to_ticks(0, gripper) == 2016 and percent_to_ticks(100, gripper) == 3446
    assert percent_to_ticks(50, gripper) == 2731 and percent_to_ticks(0, inverted) == 3446
    for motor in (gripper, inverted):
        for ticks in range(2016, 3447):
            assert percent_to_ticks(ticks_to_percent(ticks, motor), motor) == ticks
    for percent in (-0.1, 100.5, math.nan):
        with pytest.raises(ValueError, match=r"servo 6: .* % is outside \[0, 100\]"):
            percent_to_ticks(percent, gripper)


def test_a_servo_holds_the_calibration_written_to_it(lerobot_file):
    calibration = load_calibration(lerobot_file)
    with FakeFeetechBus(so101_servos()) as fake, FeetechBus.open(fake.port, timeout=0.05) as bus:
        factory = read_calibration(bus, calibration)  # offset 0, the whole turn
        assert factory["gripper"] == dataclasses.replace(
            calibration["gripper"], homing_offset=0, range_min=0, range_max=4095
        )
        assert factory != calibration
        bus.set_torque(SO101_FOLLOWER_MOTORS.values(), True)
        write_calibration(bus, calibration)
        assert read_calibration(bus, calibration) == calibration
        assert bus.sync_read(TORQUE_ENABLE, [1, 6]) == {1: 0, 6: 0}  # left off


def test_the_fake_arm_starts_calibrated_and_mid_range(lerobot_file):
    calibration = load_calibration(lerobot_file)
    servos = so101_servos(calibration)
    assert servos[6].present_position() == round((2016 + 3446) / 2)
    fake = FakeFeetechBus(servos, calibration=calibration)
    with fake, FeetechBus.open(fake.port, timeout=0.05) as bus:
        assert read_calibration(bus, calibration) == calibration
    with pytest.raises(ValueError, match="calibration shoulder_lift: no servo 2 on this bus"):
        FakeFeetechBus({1: servos[1]}, calibration=calibration)
