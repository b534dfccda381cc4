"""The Feetech SCS/STS serial bus of an SO-101 arm's STS3215 servos: packets, the control
table, and `FeetechBus`, which talks to the servos through a serial port.

Written from the protocol's documentation, without the vendor SDK. Where each fact comes from:

- Framing: `0xFF 0xFF ID LEN INSTR PARAMS... CHECKSUM`, with LEN = len(PARAMS) + 2 and
  CHECKSUM = ~(ID + LEN + INSTR + PARAMS...) & 0xFF. A status packet (a servo's answer)
  has the servo's error byte where an instruction packet has its instruction. Sources:
  Feetech's "SCS communication protocol" manual, §2-3 (its examples are the tests' bytes);
  Feetech's Python SDK, `scservo_sdk/protocol_packet_handler.py` (`txPacket`, `rxPacket`,
  the PKT_* indices, packets of at most 250 bytes).
- Instructions: PING 0x01, READ 0x02, WRITE 0x03, SYNC_READ 0x82, SYNC_WRITE 0x83. The
  broadcast id is 0xFE, and servo ids run 0-0xFC (`scservo_sdk/scservo_def.py`:
  BROADCAST_ID, MAX_ID, INST_*; FTServo `src/INST.h`). No servo answers a broadcast. A
  SYNC WRITE carries each servo's id and L bytes, and gets no answer. A SYNC READ names the
  servos, and each answers with one status packet, in the order named (manual §4.6-4.7;
  FTServo `src/SCS.cpp`: `syncWrite`, `syncReadPacketTx`). The STS series has SYNC READ;
  LeRobot's `motors/feetech/feetech.py` refuses it only for protocol 1, the SCS series.
- The error byte: bit 0 input voltage, 1 angle sensor, 2 overheat, 3 overcurrent
  ("OverEle"), 5 overload (`protocol_packet_handler.py`: ERRBIT_*). Other bits are
  reported by number.
- The STS3215's control table: LeRobot `src/lerobot/motors/feetech/tables.py`
  (STS_SMS_SERIES_CONTROL_TABLE; model number 777 in MODEL_NUMBER_TABLE) and FTServo
  `src/SMS_STS.h`. Words are little-endian on the STS series (the manual, §1; FTServo
  `SCS::Host2SCS` with End = 0, the SMS_STS default). The signed registers are
  sign-magnitude: the sign is bit 15, bit 11 for Homing_Offset, bit 10 for Present_Load
  (LeRobot's STS_SMS_SERIES_ENCODINGS_TABLE; FTServo `src/SMS_STS.cpp`, `ReadLoad` and
  `ReadCurrent`).

Failures. Each is a `BusError`, which is an `ArmError`, so the play loop stops cleanly on it
with its state saved.

- A servo that does not answer within `timeout`: the request is sent again, `retries` times
  at most, then `NoResponseError` names the servo. That takes at most
  (retries + 1) * (timeout + poll) seconds.
- An answer with a wrong checksum: retried the same way, then `ChecksumError`.
- An answer with error bits set: `ServoFault`, at once, naming the servo and its flags. The
  servo did answer, and sending again does not clear a fault. `feedback` reports the flags
  instead of raising: a gripper stalled on a block may answer with the overload bit.
- The port fails (the USB adapter unplugged, the fake bus closed): `PortLostError`. The bus
  is then dead; open a new one.

Nothing here switches torque off on an error: an SO-101 without torque folds under its own
weight. A lost bus leaves every servo holding its last goal, torque on. `close()` leaves
torque as it is too; LeRobot's `disconnect()`, by contrast, switches it off by default.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from types import TracebackType
from typing import Protocol, TypeVar

from jaxcur.robot.seams import ArmError

__all__ = [
    "ACCELERATION",
    "BROADCAST_ID",
    "DEFAULT_BAUDRATE",
    "FEEDBACK",
    "GOAL_POSITION",
    "GOAL_VELOCITY",
    "HOMING_OFFSET",
    "LOCK",
    "MAX_ID",
    "MAX_POSITION_LIMIT",
    "MIN_POSITION_LIMIT",
    "MODEL_NUMBER",
    "MOVING",
    "OPERATING_MODE",
    "PRESENT_CURRENT",
    "PRESENT_LOAD",
    "PRESENT_POSITION",
    "PRESENT_TEMPERATURE",
    "PRESENT_VELOCITY",
    "PRESENT_VOLTAGE",
    "STS3215_MODEL_NUMBER",
    "TORQUE_ENABLE",
    "BusError",
    "ChecksumError",
    "Feedback",
    "FeetechBus",
    "Instruction",
    "NoResponseError",
    "Packet",
    "PortLostError",
    "Register",
    "SerialPort",
    "ServoError",
    "ServoFault",
    "checksum",
    "take_packet",
]

log = logging.getLogger("feetech")

HEADER = b"\xff\xff"
BROADCAST_ID = 0xFE
MAX_ID = 0xFC
MAX_PACKET = 250  # bytes, header to checksum (TXPACKET_MAX_LEN, RXPACKET_MAX_LEN)
DEFAULT_BAUDRATE = 1_000_000  # the STS3215's factory rate, LeRobot's DEFAULT_BAUDRATE
STS3215_MODEL_NUMBER = 777
POLL_S = 0.01  # the longest one read of the port blocks: how late a timeout may be seen
T = TypeVar("T")


class Instruction(enum.IntEnum):
    """The instructions of an instruction packet."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83


class ServoError(enum.IntFlag):
    """The error byte of a status packet: what the servo reports wrong with itself."""

    VOLTAGE = 0x01  # input voltage out of range
    ANGLE = 0x02  # the angle sensor
    OVERHEAT = 0x04
    OVERCURRENT = 0x08
    OVERLOAD = 0x20  # the load stayed over the overload torque for the protection time


def describe(faults: int) -> str:
    """The flags of an error byte by name ('overload, bit 4'); 'none' for 0."""
    names = [flag.name.lower() for flag in ServoError if faults & flag and flag.name]
    names += [f"bit {bit}" for bit in range(8) if faults & (1 << bit) & ~sum(ServoError)]
    return ", ".join(names) or "none"


# --- errors -------------------------------------------------------------------------------


class BusError(ArmError):
    """The servo bus failed (an `ArmError`: the play loop stops on it with its state saved)."""


class NoResponseError(BusError):
    """A servo did not answer, after every try."""

    def __init__(self, servo_id: int, tries: int, timeout: float, partial: int = 0) -> None:
        self.servo_id, self.tries, self.timeout = servo_id, tries, timeout
        heard = f"; {partial} bytes of an unfinished answer came" if partial else ""
        super().__init__(
            f"servo {servo_id} did not answer ({tries} tries, {timeout:g} s each{heard}): "
            "check its cable, its power and that its id is right"
        )


class ChecksumError(BusError):
    """A packet whose checksum is wrong (noise on the line, or a bad baud rate)."""

    def __init__(self, servo_id: int, expected: int, got: int, packet: bytes) -> None:
        self.servo_id, self.expected, self.got, self.packet = servo_id, expected, got, packet
        super().__init__(
            f"a packet from servo {servo_id} has checksum 0x{got:02X}, not 0x{expected:02X}: "
            f"{packet.hex(' ')}"
        )


class ServoFault(BusError):  # noqa: N818 (a fault the servo reports, not an error of ours)
    """A servo answered with error bits set; `params` is the data it sent with them."""

    def __init__(self, servo_id: int, faults: int, params: bytes = b"") -> None:
        self.servo_id, self.faults, self.params = servo_id, ServoError(faults), params
        super().__init__(f"servo {servo_id} reports a fault: {describe(faults)}")


class PortLostError(BusError):
    """The serial port failed: unplugged, or its other end closed."""

    def __init__(self, name: str, error: BaseException) -> None:
        self.name = name
        super().__init__(
            f"the servo bus on {name} is gone ({error}): reconnect the adapter and open it again"
        )


# --- packets and registers ----------------------------------------------------------------


def checksum(body: bytes) -> int:
    """~(ID + LEN + INSTR or error + PARAMS...) & 0xFF, the packet's last byte."""
    return ~sum(body) & 0xFF


@dataclasses.dataclass(frozen=True)
class Packet:
    """One packet: to a servo, `code` is the instruction; from one, its error byte."""

    servo_id: int
    code: int
    params: bytes = b""

    def encode(self) -> bytes:
        """The packet's bytes, header to checksum."""
        body = bytes((self.servo_id, len(self.params) + 2, self.code)) + self.params
        if len(body) + 3 > MAX_PACKET:
            raise ValueError(f"a packet of {len(body) + 3} bytes: at most {MAX_PACKET}")
        return HEADER + body + bytes((checksum(body),))


def take_packet(buffer: bytearray) -> Packet | None:
    """Removes the first whole packet from `buffer` and returns it; None while none is whole.

    Bytes before a header are dropped (noise, or the rest of an answer given up on), and so
    is a header that cannot start a packet (id 0xFF, a length out of range). Raises
    `ChecksumError` for a whole packet whose checksum is wrong, which is dropped too.
    """
    while True:
        start = buffer.find(HEADER)
        if start < 0:  # keep a last 0xFF: it may be half a header
            del buffer[: len(buffer) - buffer.endswith(b"\xff")]
            return None
        del buffer[:start]
        if len(buffer) < 4:
            return None
        servo_id, length = buffer[2], buffer[3]
        if servo_id == 0xFF or length < 2 or length + 4 > MAX_PACKET:
            del buffer[0]
            continue
        if len(buffer) < length + 4:
            return None
        packet = bytes(buffer[: length + 4])
        del buffer[: length + 4]
        body, got = packet[2:-1], packet[-1]
        if checksum(body) != got:
            raise ChecksumError(servo_id, checksum(body), got, packet)
        return Packet(servo_id, body[2], body[3:])


@dataclasses.dataclass(frozen=True)
class Register:
    """A field of the servo's control table: `size` bytes from `address`, little-endian;
    sign-magnitude with its sign in bit `sign_bit` where that is set."""

    name: str
    address: int
    size: int
    sign_bit: int | None = None

    @property
    def bounds(self) -> tuple[int, int]:
        """The lowest and highest value the register holds."""
        if self.sign_bit is None:
            return 0, 256**self.size - 1
        return -((1 << self.sign_bit) - 1), (1 << self.sign_bit) - 1

    def encode(self, value: int) -> bytes:
        """`value` as the register holds it; ValueError naming the register if it cannot."""
        low, high = self.bounds
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise ValueError(f"{self.name}={value!r}: expected an integer in [{low}, {high}]")
        raw = value if self.sign_bit is None else abs(value) | ((value < 0) << self.sign_bit)
        return raw.to_bytes(self.size, "little")

    def decode(self, data: bytes) -> int:
        """The value the register's bytes hold."""
        raw = int.from_bytes(data, "little")
        if self.sign_bit is None:
            return raw
        magnitude = raw & ((1 << self.sign_bit) - 1)
        return -magnitude if raw >> self.sign_bit & 1 else magnitude


MODEL_NUMBER = Register("Model_Number", 3, 2)  # read-only; 777 on an STS3215
MIN_POSITION_LIMIT = Register("Min_Position_Limit", 9, 2)  # EEPROM: range_min
MAX_POSITION_LIMIT = Register("Max_Position_Limit", 11, 2)  # EEPROM: range_max
HOMING_OFFSET = Register("Homing_Offset", 31, 2, sign_bit=11)  # EEPROM: homing_offset
OPERATING_MODE = Register("Operating_Mode", 33, 1)  # 0: position servo
TORQUE_ENABLE = Register("Torque_Enable", 40, 1)
ACCELERATION = Register("Acceleration", 41, 1)
GOAL_POSITION = Register("Goal_Position", 42, 2, sign_bit=15)
GOAL_VELOCITY = Register("Goal_Velocity", 46, 2, sign_bit=15)  # FTServo: GOAL_SPEED; ticks/s
LOCK = Register("Lock", 55, 1)  # 0: EEPROM writes are kept through a power cycle
PRESENT_POSITION = Register("Present_Position", 56, 2, sign_bit=15)
PRESENT_VELOCITY = Register("Present_Velocity", 58, 2, sign_bit=15)  # ticks/s
PRESENT_LOAD = Register("Present_Load", 60, 2, sign_bit=10)  # 0.1 % of the drive, 0-1000
PRESENT_VOLTAGE = Register("Present_Voltage", 62, 1)  # 0.1 V
PRESENT_TEMPERATURE = Register("Present_Temperature", 63, 1)  # degrees C
MOVING = Register("Moving", 66, 1)
PRESENT_CURRENT = Register("Present_Current", 69, 2, sign_bit=15)
# Present_Position to Present_Current in one read, as FTServo's `SMS_STS::FeedBack` reads it
FEEDBACK = Register("Feedback", PRESENT_POSITION.address, 70 - 56 + 1)


@dataclasses.dataclass(frozen=True)
class Feedback:
    """What a servo reports about its motion (`FeetechBus.feedback`), in the control
    table's units; `faults` is the error byte of its answer."""

    position: int  # ticks, as the servo reports them (its Homing_Offset applied)
    velocity: int  # ticks/s, signed
    load: int  # 0.1 % of the drive, signed with the direction it pushes
    voltage: int  # 0.1 V
    temperature: int  # degrees C
    moving: bool
    current: int  # the servo's own units, signed
    faults: ServoError

    @classmethod
    def decode(cls, data: bytes, faults: int) -> Feedback:
        """From the bytes of a `FEEDBACK` read and the answer's error byte."""

        def field(register: Register) -> int:
            start = register.address - FEEDBACK.address
            return register.decode(data[start : start + register.size])

        return cls(
            position=field(PRESENT_POSITION),
            velocity=field(PRESENT_VELOCITY),
            load=field(PRESENT_LOAD),
            voltage=field(PRESENT_VOLTAGE),
            temperature=field(PRESENT_TEMPERATURE),
            moving=bool(field(MOVING)),
            current=field(PRESENT_CURRENT),
            faults=ServoError(faults),
        )

    def stalled(self, goal: int, tolerance: int) -> bool:
        """Whether the servo has stopped more than `tolerance` ticks short of `goal`: a
        gripper closed on a block, or a joint against an obstacle."""
        return not self.moving and abs(goal - self.position) > tolerance


# --- the bus ------------------------------------------------------------------------------


def _check_id(servo_id: int) -> int:
    """`servo_id`, if a servo can have it; ValueError otherwise (the broadcast id included:
    no servo answers it)."""
    if isinstance(servo_id, bool) or not isinstance(servo_id, int) or not 0 <= servo_id <= MAX_ID:
        raise ValueError(f"servo id {servo_id!r}: expected an integer in [0, {MAX_ID}]")
    return servo_id


class SerialPort(Protocol):
    """What the bus needs of a port: pyserial's `serial.Serial` has it."""

    @property
    def in_waiting(self) -> int: ...

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes) -> int | None: ...

    def close(self) -> None: ...


class FeetechBus:
    """The servos on one serial port, one request at a time.

    `read` and `write` reach one servo, `sync_read` and `sync_write` several at once, with
    the values in the register's own units (ticks, for the positions; see
    `feetech_calibration` for radians). What an arm backend needs: `set_torque`,
    `sync_write(GOAL_POSITION, goals)`, `sync_read(PRESENT_POSITION, ids)` (or
    `PRESENT_LOAD`), and `feedback(ids)[id].stalled(goal, tolerance)` for the gripper.

    `timeout` is how long one try waits for an answer (seconds); `retries` is how many
    times a request is sent again when no answer comes or its checksum is wrong. Use
    `FeetechBus.open(path)`, or pass a port that is already open; `close()` it, or use a
    `with` block. Failures: the module docstring.
    """

    def __init__(
        self,
        port: SerialPort,
        *,
        name: str = "the serial port",
        timeout: float = 0.1,
        retries: int = 2,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not timeout > 0:
            raise ValueError(f"timeout={timeout!r}: expected a number of seconds > 0")
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise ValueError(f"retries={retries!r}: expected an integer >= 0")
        self.name, self.timeout, self.retries = name, timeout, retries
        self._port, self._clock = port, clock
        self._buffer = bytearray()
        self._closed = False
        self._lost: OSError | None = None  # why the port failed, once it has

    @classmethod
    def open(
        cls,
        path: str,
        *,
        baudrate: int = DEFAULT_BAUDRATE,
        timeout: float = 0.1,
        retries: int = 2,
    ) -> FeetechBus:
        """Opens the serial port at `path` (pyserial, the `so101` extra); `BusError` naming
        the path if it cannot be opened."""
        try:
            import serial
        except ImportError as error:
            raise BusError("the servo bus needs pyserial: pip install 'jaxcur[so101]'") from error
        try:
            port = serial.Serial(path, baudrate=baudrate, timeout=min(timeout, POLL_S))
        except (OSError, ValueError) as error:
            raise BusError(f"cannot open the servo bus on {path}: {error}") from error
        try:
            return cls(port, name=path, timeout=timeout, retries=retries)
        except ValueError:
            port.close()
            raise

    def close(self) -> None:
        """Closes the port; torque stays as it is. Idempotent."""
        if not self._closed:
            self._closed = True
            try:
                self._port.close()
            except OSError as error:
                log.debug("closing %s: %s", self.name, error)

    def __enter__(self) -> FeetechBus:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.close()

    # -- requests --

    def ping(self, servo_id: int) -> int:
        """Pings the servo and returns its model number (777: an STS3215), as the SDK's
        `ping` does."""
        self._transact(Packet(servo_id, Instruction.PING), [servo_id])
        return self.read(servo_id, MODEL_NUMBER)

    def read(self, servo_id: int, register: Register) -> int:
        """The register's value on one servo."""
        request = Packet(servo_id, Instruction.READ, bytes((register.address, register.size)))
        (answer,) = self._transact(request, [servo_id])
        return register.decode(self._data(answer, register.size))

    def write(self, servo_id: int, register: Register, value: int) -> None:
        """Writes the register of one servo, which acknowledges it."""
        data = bytes((register.address,)) + register.encode(value)
        self._transact(Packet(servo_id, Instruction.WRITE, data), [servo_id])

    def sync_read(self, register: Register, servo_ids: Sequence[int]) -> dict[int, int]:
        """The register's value on each servo, by id, in one request."""
        answers = self._sync_read(register, servo_ids, raise_faults=True)
        return {answer.servo_id: register.decode(answer.params) for answer in answers}

    def sync_write(self, register: Register, values: Mapping[int, int]) -> None:
        """Writes the register on several servos (id -> value) in one packet. No servo
        answers a SYNC WRITE, so nothing confirms it: read back what matters."""
        data = b"".join(bytes((_check_id(i),)) + register.encode(v) for i, v in values.items())
        header = bytes((register.address, register.size))
        self._send(Packet(BROADCAST_ID, Instruction.SYNC_WRITE, header + data))

    def set_torque(self, servo_ids: Iterable[int], enabled: bool) -> None:
        """Switches each servo's torque on or off, one acknowledged write each."""
        for servo_id in servo_ids:
            self.write(servo_id, TORQUE_ENABLE, int(enabled))

    def feedback(self, servo_ids: Sequence[int]) -> dict[int, Feedback]:
        """Position, velocity, load, voltage, temperature, moving and current of each
        servo, in one request. The one read that reports a servo's faults (in
        `Feedback.faults`) instead of raising `ServoFault`."""
        answers = self._sync_read(FEEDBACK, servo_ids, raise_faults=False)
        return {a.servo_id: Feedback.decode(a.params, a.code) for a in answers}

    # -- the exchange --

    def _sync_read(
        self, register: Register, servo_ids: Sequence[int], raise_faults: bool
    ) -> list[Packet]:
        params = bytes((register.address, register.size, *map(_check_id, servo_ids)))
        answers = self._transact(
            Packet(BROADCAST_ID, Instruction.SYNC_READ, params), servo_ids, raise_faults
        )
        for answer in answers:
            self._data(answer, register.size)
        return answers

    def _data(self, answer: Packet, size: int) -> bytes:
        if len(answer.params) != size:
            raise BusError(
                f"servo {answer.servo_id} answered {len(answer.params)} bytes to a read of "
                f"{size}: {answer.params.hex(' ')}"
            )
        return answer.params

    def _transact(
        self, request: Packet, answering: Sequence[int], raise_faults: bool = True
    ) -> list[Packet]:
        """Sends `request` and returns the answers of `answering`, in order; sends it again
        when one does not come or is corrupt, `retries` times."""
        for servo_id in answering:
            _check_id(servo_id)
        failure: NoResponseError | ChecksumError | None = None
        for attempt in range(1, self.retries + 2):
            self._drain()
            self._send(request)
            try:
                answers = [self._receive(servo_id, attempt) for servo_id in answering]
            except (NoResponseError, ChecksumError) as error:
                log.debug("%s, try %d of %d", error, attempt, self.retries + 1)
                failure = error
                continue
            for answer in answers:
                if raise_faults and answer.code:
                    raise ServoFault(answer.servo_id, answer.code, answer.params)
            return answers
        assert failure is not None
        raise failure

    def _receive(self, servo_id: int, attempt: int) -> Packet:
        deadline = self._clock() + self.timeout
        while True:
            packet = take_packet(self._buffer)
            if packet is not None:
                if packet.servo_id == servo_id:
                    return packet
                log.debug("dropped a packet of servo %d, awaiting %d", packet.servo_id, servo_id)
                continue
            if self._clock() >= deadline:
                raise NoResponseError(servo_id, attempt, self.timeout, len(self._buffer))
            self._buffer += self._io(lambda: self._port.read(self._port.in_waiting or 1))

    def _send(self, packet: Packet) -> None:
        self._io(lambda: self._port.write(packet.encode()))

    def _drain(self) -> None:
        """Drops what came in since the last request (a late answer to a given-up try)."""
        self._buffer.clear()
        self._io(lambda: self._port.read(self._port.in_waiting) if self._port.in_waiting else b"")

    def _io(self, operation: Callable[[], T]) -> T:
        if self._closed:
            raise BusError(f"the servo bus on {self.name} is closed")
        if self._lost is not None:
            raise PortLostError(self.name, self._lost)
        try:
            return operation()
        except OSError as error:  # pyserial's SerialException is an OSError
            self._lost = error
            raise PortLostError(self.name, error) from error
