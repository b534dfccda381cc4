"""The fake STS3215 bus: its kinematic servo (on a clock the test turns), what it answers
on the pty, the gripper stalled on a block, and `jaxcur-fake-so101` as a process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial

from jaxcur.apps import fake_so101
from jaxcur.apps.launch import INTERRUPTED
from jaxcur.robot.backends.feetech import (
    GOAL_POSITION,
    PRESENT_POSITION,
    STS3215_MODEL_NUMBER,
    FeetechBus,
    Instruction,
    NoResponseError,
    Packet,
    ServoError,
    ServoFault,
)
from jaxcur.robot.simtools.fake_feetech import FakeFeetechBus, KinematicServo, so101_servos

ROOT = Path(__file__).resolve().parents[3]


class Clock:
    """Time that passes only when the test says so."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_the_kinematic_servo_moves_at_its_speed_only_with_torque():
    clock = Clock()
    servo = KinematicServo(1000, speed=500.0, clock=clock)
    servo.write_goal(2000)
    clock.now = 1.0
    assert servo.present_position() == 1000  # torque off: it holds nothing, goes nowhere
    servo.torque(True)
    clock.now = 1.5
    assert servo.present_position() == 1250 and servo.present_velocity() == 500
    clock.now = 4.0
    assert servo.present_position() == 2000 and servo.present_velocity() == 0
    servo.write_goal(1900)
    clock.now = 4.1
    assert servo.present_position() == 1950 and servo.present_velocity() == -500
    assert servo.present_load() == 0


def test_the_kinematic_servo_stalls_on_an_obstacle_and_backs_away_freely():
    clock = Clock()
    gripper = KinematicServo(2048, speed=1000.0, clock=clock)
    gripper.torque(True)
    gripper.stall_at(1500, load=700)  # a block between the fingers
    gripper.write_goal(1000)  # close
    clock.now = 2.0
    assert gripper.present_position() == 1500 and gripper.present_velocity() == 0
    assert gripper.present_load() == -700  # pushing toward lower ticks
    gripper.write_goal(2500)  # open
    clock.now = 2.1
    assert gripper.present_position() == 1600 and gripper.present_load() == 0
    with pytest.raises(ValueError, match="where the servo is"):
        KinematicServo(1500, clock=clock).stall_at(1500)
    with pytest.raises(ValueError, match="speed=0"):
        KinematicServo(speed=0)


@pytest.fixture
def arm():
    servos = so101_servos(speed=30_000.0)
    with FakeFeetechBus(servos) as fake, FeetechBus.open(fake.port, timeout=0.02) as bus:
        yield fake, bus, servos


def test_a_gripper_closing_on_a_block_reports_its_stall(arm):
    fake, bus, servos = arm
    servos[6].stall_at(1500)  # a block between the fingers
    bus.set_torque([6], True)
    bus.write(6, GOAL_POSITION, 1000)
    deadline = time.monotonic() + 5
    while (held := bus.feedback([6])[6]).moving or held.position != 1500:
        assert time.monotonic() < deadline, held
    assert held.load == -800 and held.stalled(1000, tolerance=20)
    assert not held.faults
    fake.fault(6, ServoError.OVERLOAD)  # as a real STS reports once the stall lasts
    assert bus.feedback([6])[6].faults == ServoError.OVERLOAD
    with pytest.raises(ServoFault, match="overload"):
        bus.write(6, GOAL_POSITION, 2500)


def test_the_fake_answers_only_what_a_servo_would(arm):
    fake, bus, _ = arm
    bus.sync_write(GOAL_POSITION, {1: 100, 6: 200})
    assert bus.read(1, GOAL_POSITION) == 100 and bus.read(6, GOAL_POSITION) == 200
    with pytest.raises(NoResponseError, match="servo 7"):  # no such servo on the bus
        bus.ping(7)
    pings = [p.servo_id for p in fake.received() if p.code == Instruction.PING]
    assert pings == [7, 7, 7]


def test_the_fake_ignores_a_corrupt_packet_and_waits_for_the_rest_of_one():
    ping, answer = Packet(1, Instruction.PING).encode(), bytes.fromhex("ff ff 01 02 00 fc")
    with FakeFeetechBus({1: KinematicServo()}) as fake:
        with serial.Serial(fake.port, timeout=0.05) as port:
            port.write(b"\x13" + ping[:-1] + b"\x00")  # noise, then a bad checksum
            assert port.read(1) == b""  # not answered
            port.write(ping[:4])
            assert port.read(1) == b""  # half a packet: not yet
            port.write(ping[4:])
            assert port.read(6) == answer
        assert [p.servo_id for p in fake.received()] == [1]


def test_the_fake_refuses_an_id_no_servo_can_have():
    with pytest.raises(ValueError, match="servo id 253"):
        FakeFeetechBus({253: KinematicServo()})


def test_jaxcur_fake_so101_serves_until_ctrl_c():
    process = subprocess.Popen(
        [sys.executable, "-m", "jaxcur.apps.fake_so101", "--speed", "5000"],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert process.stdout is not None
        port = process.stdout.readline().strip()
        assert port.startswith("/dev/pts/"), port
        with FeetechBus.open(port, timeout=0.1) as bus:
            assert [bus.ping(i) for i in range(1, 7)] == [STS3215_MODEL_NUMBER] * 6
            assert bus.read(3, PRESENT_POSITION) == 2048
        os.killpg(process.pid, signal.SIGINT)
        _, err = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == INTERRUPTED, err
    assert "interrupted (Ctrl-C): the fake bus is closed" in err and "Traceback" not in err


def test_jaxcur_fake_so101_refuses_a_bad_calibration_file(tmp_path, capsys):
    bad = tmp_path / "follower.json"
    bad.write_text('{"gripper": {"id": 6}}')
    assert fake_so101.main(["--calibration", str(bad)]) == 2
    assert capsys.readouterr().err.startswith(f"error: {bad}: gripper: missing ['drive_mode'")
    with pytest.raises(SystemExit) as exited:
        fake_so101.main(["--speed", "0"])
    assert exited.value.code == 2
    assert "'0' is not allowed: expected ticks/s > 0" in capsys.readouterr().err
