"""The Feetech STS protocol against bytes worked out by hand and the manual's examples, then
the real `FeetechBus` over pyserial against the fake bus on a pty
(`jaxcur.robot.simtools.fake_feetech`): a session, and every failure as its own test.

The manual is Feetech's "SCS communication protocol" (§4: PING example 1, READ example 2,
WRITE examples 3 and 4, SYNC WRITE example 7, SYNC READ example 8).
"""

from __future__ import annotations

import time

import pytest

from jaxcur.robot.backends.feetech import (
    BROADCAST_ID,
    GOAL_POSITION,
    HOMING_OFFSET,
    MODEL_NUMBER,
    PRESENT_LOAD,
    PRESENT_POSITION,
    STS3215_MODEL_NUMBER,
    TORQUE_ENABLE,
    BusError,
    ChecksumError,
    Feedback,
    FeetechBus,
    Instruction,
    NoResponseError,
    Packet,
    PortLostError,
    ServoError,
    ServoFault,
    checksum,
    describe,
    take_packet,
)
from jaxcur.robot.seams import ArmError
from jaxcur.robot.simtools.fake_feetech import FakeFeetechBus, KinematicServo

TIMEOUT = 0.02  # seconds one try waits: the fake answers in well under a millisecond
FAST = 30_000.0  # ticks/s: a move of the tests takes a few milliseconds


def hexbytes(text: str) -> bytes:
    return bytes.fromhex(text)


# --- packets ------------------------------------------------------------------------------


def test_the_checksum_is_the_inverted_low_byte_of_the_sum():
    # manual example 1: ~(0x01 + 0x02 + 0x01) = ~0x04 = 0xFB
    assert checksum(bytes((0x01, 0x02, 0x01))) == 0xFB
    # example 3, a sum over a byte: 0xFE + 0x04 + 0x03 + 0x05 + 0x01 = 0x10B; ~0x0B = 0xF4
    assert checksum(bytes((0xFE, 0x04, 0x03, 0x05, 0x01))) == 0xF4


def test_instruction_packets_are_the_manuals_bytes():
    assert Packet(1, Instruction.PING).encode() == hexbytes("ff ff 01 02 01 fb")
    read = Packet(1, Instruction.READ, bytes((PRESENT_POSITION.address, 2)))
    assert read.encode() == hexbytes("ff ff 01 04 02 38 02 be")
    set_id = Packet(BROADCAST_ID, Instruction.WRITE, bytes((5, 1)))
    assert set_id.encode() == hexbytes("ff ff fe 04 03 05 01 f4")
    # example 4: position 2048, time 0, speed 1000 from address 0x2A, little-endian words
    goal = bytes((GOAL_POSITION.address,)) + hexbytes("00 08 00 00 e8 03")
    assert Packet(1, Instruction.WRITE, goal).encode() == hexbytes(
        "ff ff 01 09 03 2a 00 08 00 00 e8 03 d5"
    )


def test_sync_packets_are_the_manuals_bytes():
    each = hexbytes("00 08 00 00 e8 03")
    params = bytes((0x2A, 6)) + b"".join(bytes((i,)) + each for i in (1, 2, 3, 4))
    assert Packet(BROADCAST_ID, Instruction.SYNC_WRITE, params).encode() == hexbytes(
        "ff ff fe 20 83 2a 06 01 00 08 00 00 e8 03 02 00 08 00 00 e8 03"
        " 03 00 08 00 00 e8 03 04 00 08 00 00 e8 03 58"
    )
    query = Packet(BROADCAST_ID, Instruction.SYNC_READ, bytes((0x38, 8, 1, 2)))
    assert query.encode() == hexbytes("ff ff fe 06 82 38 08 01 02 36")


def test_status_packets_decode_to_the_manuals_values():
    buffer = bytearray(hexbytes("ff ff 01 04 00 18 05 dd"))  # example 2's answer
    answer = take_packet(buffer)
    assert answer == Packet(1, 0, hexbytes("18 05")) and not buffer
    assert PRESENT_POSITION.decode(answer.params) == 1304
    # example 8's answers, both in one buffer: position, speed, load, voltage, temperature
    buffer = bytearray(
        hexbytes(
            "ff ff 01 0a 00 00 08 00 00 00 00 79 1e 55 ff ff 02 0a 00 ff 07 00 00 00 00 77 23 53"
        )
    )
    first, second = take_packet(buffer), take_packet(buffer)
    assert (first.servo_id, second.servo_id) == (1, 2) and take_packet(buffer) is None
    assert PRESENT_POSITION.decode(first.params[:2]) == 2048
    assert PRESENT_POSITION.decode(second.params[:2]) == 2047
    assert (first.params[6], first.params[7]) == (0x79, 0x1E)  # 12.1 V, 30 degrees C


def test_take_packet_skips_noise_and_waits_for_the_rest():
    whole = hexbytes("ff ff 01 02 00 fc")
    buffer = bytearray(hexbytes("00 13 ff") + whole[:4])
    assert take_packet(buffer) is None  # incomplete: kept
    assert buffer == bytearray(whole[:4])
    buffer += whole[4:]
    assert take_packet(buffer) == Packet(1, 0) and not buffer
    buffer = bytearray(hexbytes("ff") + whole)  # three 0xFF: the packet starts one later
    assert take_packet(buffer) == Packet(1, 0)
    buffer = bytearray(hexbytes("12 34 ff"))  # no header: only the last 0xFF is kept
    assert take_packet(buffer) is None and buffer == bytearray(b"\xff")


def test_a_bad_checksum_raises_and_drops_the_packet():
    buffer = bytearray(hexbytes("ff ff 01 02 00 fd ff ff 02 02 00 fb"))
    with pytest.raises(ChecksumError) as raised:
        take_packet(buffer)
    assert (raised.value.servo_id, raised.value.expected, raised.value.got) == (1, 0xFC, 0xFD)
    assert "servo 1" in str(raised.value) and "ff ff 01 02 00 fd" in str(raised.value)
    assert take_packet(buffer) == Packet(2, 0)


def test_the_error_byte_names_its_flags():
    assert ServoError(0x21) == ServoError.VOLTAGE | ServoError.OVERLOAD
    assert describe(0x01) == "voltage"
    assert describe(0x02 | 0x04 | 0x08) == "angle, overheat, overcurrent"
    assert describe(0x20) == "overload"
    assert describe(0x50) == "bit 4, bit 6"  # no name in the SDK
    assert describe(0) == "none"
    fault = ServoFault(6, 0x28)
    assert fault.faults == ServoError.OVERCURRENT | ServoError.OVERLOAD
    assert str(fault) == "servo 6 reports a fault: overcurrent, overload"


def test_registers_are_little_endian_and_sign_magnitude():
    assert GOAL_POSITION.encode(2048) == hexbytes("00 08")
    assert GOAL_POSITION.encode(-5) == hexbytes("05 80")  # bit 15 is the sign
    assert GOAL_POSITION.decode(hexbytes("05 80")) == -5
    assert PRESENT_LOAD.decode(hexbytes("05 04")) == -5  # Present_Load's sign is bit 10
    assert PRESENT_LOAD.decode(hexbytes("e8 03")) == 1000
    assert HOMING_OFFSET.encode(-1470) == (0x0800 | 1470).to_bytes(2, "little")  # bit 11
    assert HOMING_OFFSET.decode(HOMING_OFFSET.encode(-1470)) == -1470
    assert MODEL_NUMBER.decode(hexbytes("09 03")) == STS3215_MODEL_NUMBER
    assert HOMING_OFFSET.bounds == (-2047, 2047) and TORQUE_ENABLE.bounds == (0, 255)
    for register, value in ((HOMING_OFFSET, 2048), (TORQUE_ENABLE, 256), (MODEL_NUMBER, -1)):
        with pytest.raises(ValueError, match=register.name):
            register.encode(value)
    with pytest.raises(ValueError, match=r"Goal_Position=1\.5"):
        GOAL_POSITION.encode(1.5)  # type: ignore[arg-type]


def test_feedback_says_when_a_servo_stopped_short_of_its_goal():
    still = Feedback(1500, 0, -800, 120, 30, False, 0, ServoError(0))
    assert still.stalled(goal=1000, tolerance=20) and not still.stalled(1510, 20)
    assert not Feedback(1500, -900, 0, 120, 30, True, 0, ServoError(0)).stalled(1000, 20)


# --- the bus over a pty -------------------------------------------------------------------


@pytest.fixture
def fake():
    servos = {1: KinematicServo(speed=FAST), 2: KinematicServo(1000, speed=FAST)}
    with FakeFeetechBus(servos) as bus:
        yield bus


@pytest.fixture
def bus(fake):
    with FeetechBus.open(fake.port, timeout=TIMEOUT, retries=2) as bus:
        yield bus


def until(condition, seconds: float = 5.0):
    """Polls `condition()` until it returns a truthy value, or fails after `seconds`."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.002)
    raise AssertionError(f"not reached in {seconds} s")


def requests_to(fake: FakeFeetechBus, servo_id: int, instruction: Instruction) -> int:
    return sum(p.servo_id == servo_id and p.code == instruction for p in fake.received())


def test_a_session_pings_moves_and_polls_the_servos(fake, bus):
    assert bus.ping(1) == bus.ping(2) == STS3215_MODEL_NUMBER
    bus.set_torque([1, 2], True)
    assert bus.read(1, TORQUE_ENABLE) == 1
    bus.write(1, GOAL_POSITION, 3000)
    until(lambda: abs(bus.read(1, PRESENT_POSITION) - 3000) <= 2)
    bus.sync_write(GOAL_POSITION, {1: 1200, 2: 2500})
    goals = {1: 1200, 2: 2500}
    until(lambda: bus.sync_read(PRESENT_POSITION, [1, 2]) == goals)
    assert bus.sync_read(PRESENT_LOAD, [1, 2]) == {1: 0, 2: 0}
    feedback = bus.feedback([2, 1])
    assert list(feedback) == [2, 1]
    assert feedback[1] == Feedback(1200, 0, 0, 120, 30, False, 0, ServoError(0))
    assert [p.code for p in fake.received()].count(Instruction.SYNC_WRITE) == 1


def test_a_silent_servo_is_a_no_response_error_after_the_retries(fake, bus):
    fake.silence(2)
    start = time.monotonic()
    with pytest.raises(NoResponseError) as raised:
        bus.read(2, PRESENT_POSITION)
    elapsed = time.monotonic() - start
    assert raised.value.servo_id == 2 and raised.value.tries == 3
    assert str(raised.value).startswith("servo 2 did not answer (3 tries, 0.02 s each)")
    assert requests_to(fake, 2, Instruction.READ) == 3  # sent, then sent again twice
    assert 3 * TIMEOUT <= elapsed < 1.0  # each try waited its timeout, and no longer
    assert isinstance(raised.value, BusError) and isinstance(raised.value, ArmError)
    assert bus.ping(1) == STS3215_MODEL_NUMBER  # the rest of the bus works on


def test_a_servo_that_misses_one_answer_is_asked_again(fake, bus):
    fake.silence(1, answers=1)
    assert bus.read(1, MODEL_NUMBER) == STS3215_MODEL_NUMBER
    assert requests_to(fake, 1, Instruction.READ) == 2


def test_a_silent_servo_in_a_sync_read_is_named(fake, bus):
    fake.silence(1)
    with pytest.raises(NoResponseError, match="servo 1 did not answer"):
        bus.sync_read(PRESENT_POSITION, [2, 1])
    fake.silence(1, answers=0)
    assert set(bus.sync_read(PRESENT_POSITION, [2, 1])) == {1, 2}


def test_a_corrupt_answer_is_asked_again(fake, bus):
    fake.corrupt(2, answers=1)
    assert bus.read(2, PRESENT_POSITION) == 1000
    assert requests_to(fake, 2, Instruction.READ) == 2


def test_a_servo_that_always_answers_corrupt_is_a_checksum_error(fake, bus):
    fake.corrupt(1)
    with pytest.raises(ChecksumError) as raised:
        bus.ping(1)
    assert raised.value.servo_id == 1 and raised.value.got == raised.value.expected ^ 0xFF
    assert requests_to(fake, 1, Instruction.PING) == 3


def test_an_overloaded_servo_is_a_servo_fault_at_once(fake, bus):
    bus.set_torque([1], True)
    fake.fault(1, ServoError.OVERLOAD)
    with pytest.raises(ServoFault) as raised:
        bus.write(1, GOAL_POSITION, 2500)
    assert raised.value.servo_id == 1 and raised.value.faults == ServoError.OVERLOAD
    assert str(raised.value) == "servo 1 reports a fault: overload"
    assert requests_to(fake, 1, Instruction.WRITE) == 2  # the torque, then this once
    with pytest.raises(ServoFault, match="servo 1 reports a fault: overload"):
        bus.sync_read(PRESENT_POSITION, [2, 1])
    feedback = bus.feedback([1, 2])  # reports the fault instead of raising
    assert feedback[1].faults == ServoError.OVERLOAD and feedback[2].faults == ServoError(0)
    fake.fault(1, ServoError(0))
    bus.write(1, GOAL_POSITION, 2500)


def test_the_port_vanishing_mid_move_is_a_port_lost_error(fake):
    slow = {3: KinematicServo(0, speed=1000.0)}
    with FakeFeetechBus(slow) as arm, FeetechBus.open(arm.port, timeout=TIMEOUT) as bus:
        bus.set_torque([3], True)
        bus.write(3, GOAL_POSITION, 4000)  # four seconds away
        until(lambda: bus.feedback([3])[3].moving)
        arm.close()  # the adapter unplugged mid-move
        start = time.monotonic()
        with pytest.raises(PortLostError) as raised:
            bus.read(3, PRESENT_POSITION)
        assert time.monotonic() - start < 1.0
        assert raised.value.name == arm.port and arm.port in str(raised.value)
        with pytest.raises(PortLostError):  # the bus is dead from then on
            bus.sync_write(GOAL_POSITION, {3: 0})


def test_a_port_that_cannot_be_opened_is_a_bus_error(tmp_path):
    with pytest.raises(BusError, match=r"cannot open the servo bus on .*no-such-port"):
        FeetechBus.open(str(tmp_path / "no-such-port"))


def test_a_closed_bus_refuses_requests(fake):
    bus = FeetechBus.open(fake.port, timeout=TIMEOUT)
    bus.close()
    bus.close()
    with pytest.raises(BusError, match="is closed"):
        bus.ping(1)


def test_the_bus_checks_its_settings_and_ids(fake, bus):
    for bad in ({"timeout": 0}, {"retries": -1}, {"retries": 1.5}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            FeetechBus.open(fake.port, **bad)
    with pytest.raises(ValueError, match=r"servo id 254: expected an integer in \[0, 252\]"):
        bus.read(BROADCAST_ID, PRESENT_POSITION)  # no servo answers the broadcast id
    with pytest.raises(ValueError, match="servo id 300"):
        bus.sync_write(GOAL_POSITION, {1: 10, 300: 10})
    with pytest.raises(ValueError, match="servo id -1"):
        bus.feedback([1, -1])
    assert fake.received() == []  # nothing was sent
