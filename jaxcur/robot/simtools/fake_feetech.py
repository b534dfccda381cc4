"""A fake bus of STS3215 servos on a pseudo-terminal, so that the real `FeetechBus` (and
later an SO-101 backend) can be run with no hardware.

`FakeFeetechBus(servos)` opens a pty (`os.openpty()`); `port` is its slave end, a path like
`/dev/pts/5`, which a client opens as it would a real adapter's `/dev/ttyACM0`
(`FeetechBus.open(fake.port)`). A thread reads instruction packets from the master end and
answers them with real status packets, as `mock-serial` does for its devices. It answers
PING, READ, WRITE, SYNC_READ and SYNC_WRITE; `jaxcur.robot.backends.feetech` describes the
protocol and its sources.

Each servo keeps a control table of its own. Writes are stored, and reads return what was
stored: the EEPROM registers, the calibration among them, the torque and the goal. A
`ServoModel` behind each servo supplies what a real servo measures: position, velocity and
load. Moving is read as velocity != 0. Voltage and temperature are constants (12.0 V,
30 degrees C). Present_Current reads 0, so use the load. The model sees ticks as the bus
reports them: the fake does not apply the servo's Homing_Offset, so writing a calibration
changes what is read back, not how the servo moves.

Failure injection, one call each: `silence` (a servo that does not answer), `corrupt`
(answers with a wrong checksum), `fault` (answers with error bits set, such as overload),
`KinematicServo.stall_at` (a gripper stopped by a block as it closes), and `close` (the
port vanishes: the client's next read or write fails, as when the adapter is unplugged).
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import threading
import time
import tty
from collections.abc import Callable, Mapping
from types import TracebackType
from typing import Protocol

from jaxcur.robot.backends.feetech import (
    BROADCAST_ID,
    GOAL_POSITION,
    GOAL_VELOCITY,
    HOMING_OFFSET,
    MAX_ID,
    MAX_POSITION_LIMIT,
    MIN_POSITION_LIMIT,
    MODEL_NUMBER,
    MOVING,
    PRESENT_LOAD,
    PRESENT_POSITION,
    PRESENT_TEMPERATURE,
    PRESENT_VELOCITY,
    PRESENT_VOLTAGE,
    STS3215_MODEL_NUMBER,
    TORQUE_ENABLE,
    ChecksumError,
    Instruction,
    Packet,
    Register,
    ServoError,
    take_packet,
)
from jaxcur.robot.backends.feetech_calibration import (
    RESOLUTION,
    SO101_FOLLOWER_MOTORS,
    Calibration,
)

__all__ = ["FakeFeetechBus", "KinematicServo", "ServoModel", "so101_servos"]

TABLE_SIZE = 256  # bytes of control table per servo: every address a packet can name
VOLTAGE = 120  # 0.1 V
TEMPERATURE = 30  # degrees C


class ServoModel(Protocol):
    """The physics of one servo, behind the fake's control table.

    Positions are in ticks as the bus reports them (Present_Position, 0..4095 a turn),
    velocity in ticks/s, load in 0.1 % of the drive (at most 1000), both signed with the
    direction of motion. The fake calls these from its serving thread, one call at a time,
    when a client writes Torque_Enable or Goal_Position and when it reads any register.
    """

    def torque(self, enabled: bool) -> None:
        """Torque on (the servo drives toward its goal) or off (it holds no position)."""
        ...

    def write_goal(self, ticks: int) -> None:
        """A new goal position."""
        ...

    def write_speed(self, ticks_per_s: int) -> None:
        """A new Goal_Velocity: the speed at which it runs to its goals (0: its top speed)."""
        ...

    def present_position(self) -> int: ...

    def present_velocity(self) -> int: ...

    def present_load(self) -> int: ...


class KinematicServo:
    """A servo that moves toward its goal at `speed` ticks/s in wall time (`clock`), with
    no load, while its torque is on.

    `stall_at(ticks, load)` puts an obstacle in its way: moving toward a goal beyond it, the
    servo stops there and pushes with `load`, as a gripper closing on a block; it moves
    away freely.
    """

    def __init__(
        self,
        position: int = RESOLUTION // 2,
        *,
        speed: float = 1000.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not speed > 0:
            raise ValueError(f"speed={speed!r}: expected ticks per second > 0")
        self.speed, self._clock = speed, clock
        self._position, self._goal = float(position), position
        self._velocity, self._enabled = 0, False
        self._obstacle: tuple[int, int, int] | None = None  # (ticks, load, the servo's side)
        self._time = clock()
        self._lock = threading.Lock()

    def torque(self, enabled: bool) -> None:
        with self._lock:
            self._advance()
            self._enabled = enabled

    def write_goal(self, ticks: int) -> None:
        with self._lock:
            self._advance()
            self._goal = ticks

    def write_speed(self, ticks_per_s: int) -> None:
        """Ignored: this servo runs at `speed` whatever Goal_Velocity says."""

    def stall_at(self, ticks: int | None, load: int = 800) -> None:
        """An obstacle at `ticks` that the servo cannot pass from where it is now, and
        pushes against with `load` (0.1 % of the drive); None removes it."""
        with self._lock:
            self._advance()
            if ticks is None:
                self._obstacle = None
                return
            if ticks == self._position:
                raise ValueError(f"an obstacle at {ticks}, where the servo is: put it ahead")
            self._obstacle = (ticks, load, 1 if self._position > ticks else -1)

    def present_position(self) -> int:
        with self._lock:
            self._advance()
            return round(self._position)

    def present_velocity(self) -> int:
        with self._lock:
            self._advance()
            return self._velocity

    def present_load(self) -> int:
        with self._lock:
            self._advance()
            if not self._enabled or self._obstacle is None:
                return 0
            at, load, side = self._obstacle
            pushing = self._position == at and (self._goal - at) * side < 0
            return -side * load if pushing else 0

    def _target(self) -> float:
        if self._obstacle is None:
            return self._goal
        at, _, side = self._obstacle
        return max(self._goal, at) if side > 0 else min(self._goal, at)

    def _advance(self) -> None:
        now = self._clock()
        step, self._time = self.speed * (now - self._time), now
        if not self._enabled:
            self._velocity = 0
            return
        gap = self._target() - self._position
        if abs(gap) <= step:
            self._position += gap
            self._velocity = 0
        else:
            self._position += math.copysign(step, gap)
            self._velocity = int(math.copysign(self.speed, gap))


def so101_servos(
    calibration: Calibration | None = None, *, speed: float = 1000.0
) -> dict[int, KinematicServo]:
    """The six servos of an SO-101 (ids 1-6, or the ids of `calibration`), each at the
    middle of its range (of the full turn without a calibration)."""
    if calibration is None:
        return {i: KinematicServo(speed=speed) for i in SO101_FOLLOWER_MOTORS.values()}
    return {
        motor.id: KinematicServo(round(motor.middle), speed=speed) for motor in calibration.values()
    }


class _Servo:
    """One fake servo: its control table, its model and the faults injected into it."""

    def __init__(self, servo_id: int, model: ServoModel) -> None:
        self.servo_id, self.model = servo_id, model
        self.table = bytearray(TABLE_SIZE)
        self.silent = 0.0  # answers to drop (math.inf: all)
        self.corrupt = 0.0  # answers to send with a wrong checksum
        self.faults = ServoError(0)
        self.store(MODEL_NUMBER, STS3215_MODEL_NUMBER)
        self.table[5] = servo_id  # ID (read back as written; the servo keeps answering to this)
        self.store(MAX_POSITION_LIMIT, RESOLUTION - 1)
        self.store(PRESENT_VOLTAGE, VOLTAGE)
        self.store(PRESENT_TEMPERATURE, TEMPERATURE)

    def store(self, register: Register, value: int) -> None:
        start = register.address
        self.table[start : start + register.size] = register.encode(value)

    def write(self, address: int, data: bytes) -> None:
        data = data[: TABLE_SIZE - address]
        self.table[address : address + len(data)] = data
        written = range(address, address + len(data))
        if TORQUE_ENABLE.address in written:
            self.model.torque(self.table[TORQUE_ENABLE.address] == 1)
        if any(a in written for a in range(GOAL_VELOCITY.address, GOAL_VELOCITY.address + 2)):
            start = GOAL_VELOCITY.address
            speed = GOAL_VELOCITY.decode(bytes(self.table[start : start + 2]))
            self.model.write_speed(abs(speed))
        if any(a in written for a in range(GOAL_POSITION.address, GOAL_POSITION.address + 2)):
            start = GOAL_POSITION.address
            self.model.write_goal(GOAL_POSITION.decode(bytes(self.table[start : start + 2])))

    def read(self, address: int, size: int) -> bytes:
        """The table's bytes, with what the model measures now (each value held to what
        its register can hold)."""
        velocity = self.model.present_velocity()
        measured = (
            (PRESENT_POSITION, self.model.present_position()),
            (PRESENT_VELOCITY, velocity),
            (PRESENT_LOAD, self.model.present_load()),
            (MOVING, int(velocity != 0)),
        )
        for register, value in measured:
            low, high = register.bounds
            self.store(register, min(max(value, low), high))
        return bytes(self.table[address : address + size])

    def answer(self, params: bytes = b"") -> bytes | None:
        """The status packet to send, as the injected faults make it; None: silent."""
        if self.silent > 0:
            self.silent -= 1
            return None
        packet = Packet(self.servo_id, int(self.faults), params).encode()
        if self.corrupt > 0:
            self.corrupt -= 1
            packet = packet[:-1] + bytes((packet[-1] ^ 0xFF,))
        return packet


class FakeFeetechBus:
    """STS3215 servos (id -> `ServoModel`) answering on a pty; `port` is the path to open.

    `calibration` (LeRobot's, `feetech_calibration`) is written into the servos' EEPROM
    registers first, as `lerobot-calibrate` leaves a real arm. Serves from construction
    until `close()` (or the end of a `with` block).
    """

    def __init__(
        self, servos: Mapping[int, ServoModel], *, calibration: Calibration | None = None
    ) -> None:
        for servo_id in servos:
            if not 0 <= servo_id <= MAX_ID:
                raise ValueError(f"servo id {servo_id}: expected an integer in [0, {MAX_ID}]")
        self._servos = {i: _Servo(i, model) for i, model in servos.items()}
        for name, motor in (calibration or {}).items():
            if motor.id not in self._servos:
                raise ValueError(f"calibration {name}: no servo {motor.id} on this bus")
            servo = self._servos[motor.id]
            servo.store(HOMING_OFFSET, motor.homing_offset)
            servo.store(MIN_POSITION_LIMIT, motor.range_min)
            servo.store(MAX_POSITION_LIMIT, motor.range_max)
        self._lock = threading.Lock()
        self._received: list[Packet] = []
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing, before any client opens it
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._wake_read, self._wake_write = os.pipe()
        self._stopping = False
        self._thread = threading.Thread(target=self._serve, name="fake-feetech", daemon=True)
        self._thread.start()

    # -- failure injection --

    def silence(self, servo_id: int, answers: float = math.inf) -> None:
        """The servo drops its next `answers` answers (all by default), as one whose cable
        is loose; 0 makes it answer again."""
        with self._lock:
            self._servos[servo_id].silent = answers

    def corrupt(self, servo_id: int, answers: float = math.inf) -> None:
        """The servo's next `answers` answers (all by default) carry a wrong checksum."""
        with self._lock:
            self._servos[servo_id].corrupt = answers

    def fault(self, servo_id: int, faults: ServoError) -> None:
        """Every answer of the servo carries these error bits (`ServoError(0)`: none), as
        a real servo reports overload until it is relieved."""
        with self._lock:
            self._servos[servo_id].faults = ServoError(faults)

    def received(self) -> list[Packet]:
        """The instruction packets received so far, in order."""
        with self._lock:
            return list(self._received)

    # -- lifetime --

    def close(self) -> None:
        """Stops serving and closes both ends of the pty: the port vanishes, and a client's
        next read or write on it fails. Idempotent."""
        if self._stopping:
            return
        self._stopping = True
        os.write(self._wake_write, b"x")
        self._thread.join()
        for fd in (self._master, self._slave, self._wake_read, self._wake_write):
            os.close(fd)

    def __enter__(self) -> FakeFeetechBus:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.close()

    # -- serving --

    def _serve(self) -> None:
        buffer = bytearray()
        while not self._stopping:
            ready, _, _ = select.select([self._master, self._wake_read], [], [])
            if self._master not in ready:
                continue
            try:
                buffer += os.read(self._master, 4096)
            except BlockingIOError:
                continue
            except OSError:  # the pty torn down under the thread: nothing left to serve
                return
            while True:
                try:
                    packet = take_packet(buffer)
                except ChecksumError:
                    continue  # a servo ignores a packet whose checksum is wrong
                if packet is None:
                    break
                with self._lock:
                    self._received.append(packet)
                    answers = self._answer(packet)
                for answer in answers:
                    with contextlib.suppress(BlockingIOError):  # a client that reads nothing
                        os.write(self._master, answer)

    def _answer(self, packet: Packet) -> list[bytes]:
        """The status packets that answer `packet` (held lock)."""
        code, params = packet.code, packet.params
        broadcast = packet.servo_id == BROADCAST_ID
        targets = (
            list(self._servos.values())
            if broadcast
            else [self._servos[packet.servo_id]]
            if packet.servo_id in self._servos
            else []
        )
        answers: list[bytes | None] = []
        if code == Instruction.PING:
            answers = [servo.answer() for servo in targets]
        elif code == Instruction.READ and len(params) == 2 and not broadcast:
            answers = [servo.answer(servo.read(params[0], params[1])) for servo in targets]
        elif code == Instruction.WRITE and len(params) >= 2:
            for servo in targets:
                servo.write(params[0], params[1:])
            answers = [] if broadcast else [servo.answer() for servo in targets]
        elif code == Instruction.SYNC_WRITE and broadcast and len(params) >= 2:
            address, size = params[0], params[1]
            for start in range(2, len(params) - size, size + 1):
                servo_id, data = params[start], params[start + 1 : start + 1 + size]
                if servo_id in self._servos and len(data) == size:
                    self._servos[servo_id].write(address, data)
        elif code == Instruction.SYNC_READ and broadcast and len(params) >= 2:
            address, size = params[0], params[1]
            named = [self._servos[i] for i in params[2:] if i in self._servos]
            answers = [servo.answer(servo.read(address, size)) for servo in named]
        return [answer for answer in answers if answer is not None]
