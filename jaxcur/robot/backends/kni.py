"""KNI 4.3's C wrapper (`libkni_wrapper.so`) through ctypes, in a watched child process.

KNI can end or freeze the process that calls it: `initKatana` calls `exit(1)` when nothing
listens on the Katana's port 5566 and `exit(0)` for a config file of another Katana type
(`CKatana::create`); its socket `read()` has no timeout, so a peer that accepts and never
answers blocks forever; moves and the 400/450 calibration wait without a time limit. So
every call goes through `KNIProcess`: a small worker process (`python -m
jaxcur.robot.backends.kni LIBRARY`) that loads the library and runs one call at a time, and
a parent that waits for each reply at most the timeout of the call's kind (`KNITimeouts`).
A worker that exits or does not answer in time becomes an `ArmError` naming the call; a
frozen worker is killed. Neither sends anything to the arm: the Katana's controllers keep
their last target with the motors on.

`DirectKNI` makes the same calls in this process on a loaded library, or on any object with
the library's functions (tests pass fakes); the worker serves a `DirectKNI`.

The declarations bound (`SIGNATURES`), as `kni_wrapper.cpp` defines them (KNI 4.3.0;
vendored in the ROS driver uos/katana_driver under `kni/KNI_4.3.0/`)::

    struct TPos { double X, Y, Z; double phi, theta, psi; };   // mm and radians
    int initKatana(char* configFile, char* ipaddress);  // TCP, port fixed to 5566 inside
    int calibrate(int axis);                  // axis is ignored: calibrates every axis
    int allMotorsOn(void);  int allMotorsOff(void);
    int openGripper(void);  int closeGripper(void);   // start the move, do not wait
    int moveToPos(struct TPos* pos, int velocity, int acceleration);        // PTP, IK
    int moveToPosLin(struct TPos* targetPos, int velocity, int acceleration);  // linear
    int getPosition(struct TPos* pos);
    int getEncoder(int axis, int& value);     // C++ reference: a pointer in the C ABI
    int getNumberOfMotors(void);              // the count, or -1 on failure
    int unblock(void);                        // clears a collision stop (CKatana::unBlock)
    int setCollisionDetection(int axis, bool state);   // axis ignored: all axes
    int setPositionCollisionLimit(int axis, int limit);
    int setVelocityCollisionLimit(int axis, int limit);

Every one of them returns `ERR_SUCCESS` (1) or, on a caught exception, `ERR_FAILED` (-1);
`getNumberOfMotors` returns the count or -1. The wrapper returns no other code.
"""

from __future__ import annotations

import collections
import contextlib
import ctypes
import dataclasses
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Sequence
from multiprocessing.connection import Connection
from typing import Any, Protocol

from jaxcur.core.checks import fail, is_real
from jaxcur.robot.seams import ArmError

log = logging.getLogger("kni")

KNI_SUCCESS = 1  # kni_wrapper.h: enum {ERR_NONE = 0, ERR_SUCCESS = 1}
KNI_FAILED = -1  # ERR_FAILED: what every wrapper function returns on a caught exception


class TPos(ctypes.Structure):
    """kni_wrapper.h `struct TPos`: position in mm, Z-X-Z Euler angles in radians."""

    _fields_ = [
        ("X", ctypes.c_double),
        ("Y", ctypes.c_double),
        ("Z", ctypes.c_double),
        ("phi", ctypes.c_double),
        ("theta", ctypes.c_double),
        ("psi", ctypes.c_double),
    ]


_POS = ctypes.POINTER(TPos)
_INT = ctypes.c_int
SIGNATURES: dict[str, tuple[list[Any], Any]] = {  # name: (argtypes, restype)
    "initKatana": ([ctypes.c_char_p, ctypes.c_char_p], _INT),
    "calibrate": ([_INT], _INT),
    "allMotorsOn": ([], _INT),
    "allMotorsOff": ([], _INT),
    "openGripper": ([], _INT),
    "closeGripper": ([], _INT),
    "moveToPos": ([_POS, _INT, _INT], _INT),
    "moveToPosLin": ([_POS, _INT, _INT], _INT),
    "getPosition": ([_POS], _INT),
    "getEncoder": ([_INT, ctypes.POINTER(_INT)], _INT),
    "getNumberOfMotors": ([], _INT),
    "unblock": ([], _INT),
    "setCollisionDetection": ([_INT, ctypes.c_bool], _INT),
    "setPositionCollisionLimit": ([_INT, _INT], _INT),
    "setVelocityCollisionLimit": ([_INT, _INT], _INT),
}
# The kind of each call, which picks its timeout (`KNITimeouts`).
KINDS = {
    "initKatana": "connect",
    "calibrate": "calibrate",
    "moveToPos": "move",
    "moveToPosLin": "move",
    "getPosition": "read",
    "getEncoder": "read",
    "getNumberOfMotors": "read",
}


def status_name(code: int) -> str:
    """The wrapper's name for a status; every other code is not the wrapper's."""
    if code == KNI_SUCCESS:
        return "ERR_SUCCESS"
    if code == KNI_FAILED:
        return "ERR_FAILED"
    return "not a kni_wrapper status: it returns only 1 or -1"


def load_kni(path: str | os.PathLike[str]) -> ctypes.CDLL:
    """Loads the KNI C wrapper and sets argtypes/restype of every function in `SIGNATURES`.

    `path` is a file path, or a bare name looked up like `dlopen` does (LD_LIBRARY_PATH).
    Raises `ArmError` naming the path if the library cannot be loaded or lacks a function.
    """
    try:
        lib = ctypes.CDLL(os.fspath(path))
    except OSError as err:
        raise ArmError(f"cannot load the KNI library {os.fspath(path)!r}: {err}") from err
    for name, (argtypes, restype) in SIGNATURES.items():
        try:
            function = getattr(lib, name)
        except AttributeError as err:
            raise ArmError(
                f"the KNI library {os.fspath(path)!r} has no function {name!r}: expected "
                "Neuronics' libkni_wrapper linked with KNI's base, LM and kinematics "
                "libraries (docs/robot.md, 'Building KNI')"
            ) from err
        function.argtypes = argtypes
        function.restype = restype
    return lib


class KNI(Protocol):
    """What `KatanaArm` calls: one KNI function by name, with plain Python values.

    `call(name, *args)` returns `(status, value)`: `value` is the 6 `TPos` numbers for
    `getPosition`, the encoder for `getEncoder`, None otherwise. Moves take
    `(values, velocity, acceleration)` with `values` the 6 `TPos` numbers.
    """

    def call(self, name: str, *args: Any) -> tuple[int, Any]: ...
    def close(self) -> None: ...


class DirectKNI:
    """KNI calls in this process, on `lib`: a `load_kni` library or an object with its
    functions. Keeps the config file and IP address buffers alive for as long as it lives,
    since KNI's socket keeps the `char*` it was given."""

    def __init__(self, lib: Any) -> None:
        self.lib = lib
        self._kept: tuple[Any, ...] = ()

    def call(self, name: str, *args: Any) -> tuple[int, Any]:
        """Runs KNI's `name`; see `KNI.call`."""
        if name not in SIGNATURES:
            raise ArmError(f"{name!r} is not a KNI function the adapter binds")
        function = getattr(self.lib, name)
        if name == "initKatana":
            config_file, ip_address = (ctypes.create_string_buffer(os.fsencode(a)) for a in args)
            self._kept = (config_file, ip_address)
            return int(function(config_file, ip_address)), None
        if name in ("moveToPos", "moveToPosLin"):
            values, velocity, acceleration = args
            pos = TPos(*(float(v) for v in values))
            return int(function(ctypes.pointer(pos), int(velocity), int(acceleration))), None
        if name == "getPosition":
            pos = TPos()
            status = int(function(ctypes.pointer(pos)))
            return status, [pos.X, pos.Y, pos.Z, pos.phi, pos.theta, pos.psi]
        if name == "getEncoder":
            value = ctypes.c_int(0)
            status = int(function(int(args[0]), ctypes.pointer(value)))
            return status, int(value.value)
        return int(function(*args)), None

    def close(self) -> None:
        """Nothing to end in this process: KNI keeps its connection until the process ends."""


# --- the worker process ------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class KNITimeouts:
    """Seconds the parent waits for one KNI call of each kind before it gives up on the
    worker (`KINDS`; "command" is every other call: motors, gripper, unblock, limits)."""

    start: float = 20.0  # the worker's interpreter start and the library's load
    connect: float = 20.0  # initKatana: the TCP connect and reading the arm's parameters
    calibrate: float = 300.0  # every axis to its stop (the 400/450 wait ~1-2 minutes)
    move: float = 60.0  # moveToPos/moveToPosLin block until the arm arrives
    read: float = 5.0  # getPosition, getEncoder, getNumberOfMotors
    command: float = 10.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not is_real(value) or not value > 0:
                fail(f"katana.timeouts.{field.name}", value, "expected a number > 0 (seconds)")

    def of(self, name: str) -> float:
        """The timeout of the call `name`."""
        return float(getattr(self, KINDS.get(name, "command")))


class KNIProcess:
    """KNI in a child process behind a watchdog (see the module docstring).

    Starts the worker and loads `library` in it; `ArmError` if either fails within
    `timeouts.start`. KNI's own output (it prints its errors to stdout) is logged to the
    "kni" logger and its last lines are quoted in the errors.
    """

    def __init__(self, library: str, timeouts: KNITimeouts = KNITimeouts()) -> None:
        self.library, self.timeouts = library, timeouts
        self.output: collections.deque[str] = collections.deque(maxlen=20)
        parent, child = socket.socketpair()
        self._conn: Connection | None = Connection(os.dup(parent.fileno()))
        parent.close()
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-m", "jaxcur.robot.backends.kni", library, str(child.fileno())],
                pass_fds=(child.fileno(),),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                start_new_session=True,  # the operator's Ctrl-C reaches the loop, not KNI
            )
        finally:
            child.close()
        self._reader = threading.Thread(target=self._read_output, daemon=True)
        self._reader.start()
        try:
            self._wait("loading the library", timeouts.start)
        except ArmError:
            self.close()
            raise

    @property
    def pid(self) -> int:
        """The worker's process id."""
        return self._process.pid

    def alive(self) -> bool:
        """Whether the worker is running and connected."""
        return self._conn is not None and self._process.poll() is None

    def call(self, name: str, *args: Any) -> tuple[int, Any]:
        """Runs KNI's `name` in the worker; see `KNI.call`. `ArmError` if the worker is
        gone, exits during the call, or does not answer within `timeouts.of(name)`."""
        if self._conn is None:
            raise ArmError(f"KNI {name}: the KNI worker has stopped; reconnect the arm")
        try:
            self._conn.send_bytes(json.dumps({"call": name, "args": list(args)}).encode())
        except OSError:
            self._dead(name)
        reply = self._wait(name, self.timeouts.of(name))
        return int(reply["status"]), reply.get("value")

    def close(self) -> None:
        """Ends the worker (which ends KNI's connection; nothing is sent to the arm)."""
        self._end(5.0)

    def _end(self, grace: float) -> int:
        """Closes the socket (the worker then exits after its call), waits up to `grace` s
        for the worker and kills it if it is still running (blocked inside KNI); returns
        its exit code."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        try:
            return self._process.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            self._process.kill()
            return self._process.wait()

    def _wait(self, name: str, timeout: float) -> dict[str, Any]:
        assert self._conn is not None
        try:
            ready = self._conn.poll(timeout)
            if ready:
                reply: dict[str, Any] = json.loads(self._conn.recv_bytes())
        except (EOFError, OSError):
            ready, reply = True, {}
        if not ready:
            self._end(0.0)
            raise ArmError(
                f"KNI {name} did not return within {timeout:g} s (katana.timeouts."
                f"{KINDS.get(name, 'command') if name in SIGNATURES else 'start'}); the KNI "
                "worker was killed, which ends the connection: the arm holds its last target "
                f"with its motors on.{self._said()}"
            )
        if not reply:
            self._dead(name)
        if "error" in reply:
            raise ArmError(f"KNI {name}: {reply['error']}")
        return reply

    def _dead(self, name: str) -> None:
        code = self._end(5.0)
        self._reader.join(timeout=1.0)
        if name == "initKatana":
            why = (
                "KNI calls exit(1) when nothing answers at the Katana's address (port 5566) "
                "and exit(0) when the config file is for another Katana type."
            )
        else:
            why = "Nothing more was sent to the arm: it holds its last target, motors on."
        raise ArmError(f"the KNI worker exited with code {code} during {name}. {why}{self._said()}")

    def _said(self) -> str:
        lines = [line for line in self.output if line.strip()]
        return f" KNI printed: {' | '.join(lines[-5:])}" if lines else ""

    def _read_output(self) -> None:
        stream = self._process.stdout
        assert stream is not None
        for raw in stream:
            line = raw.decode(errors="replace").rstrip()
            self.output.append(line)
            log.info("KNI: %s", line)


def serve(library: str, fd: int) -> None:
    """The worker: loads `library`, then runs each request `{"call", "args"}` read from the
    socket `fd` and answers `{"status", "value"}` (or `{"error"}`) until the socket closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    libc = ctypes.CDLL(None)
    with contextlib.suppress(AttributeError):  # die with the parent (Linux only)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    conn = Connection(fd)
    try:
        kni = DirectKNI(load_kni(library))
    except ArmError as error:
        conn.send_bytes(json.dumps({"error": str(error)}).encode())
        return
    conn.send_bytes(json.dumps({"status": KNI_SUCCESS}).encode())
    while True:
        try:
            request = json.loads(conn.recv_bytes())
        except EOFError:
            return
        try:
            status, value = kni.call(request["call"], *request["args"])
            reply: dict[str, Any] = {"status": status, "value": value}
        except (ArmError, TypeError, ValueError, ctypes.ArgumentError) as error:
            reply = {"error": f"{type(error).__name__}: {error}"}
        libc.fflush(None)  # KNI's std::cout, so its messages reach the log with the reply
        conn.send_bytes(json.dumps(reply).encode())


def check(library: str) -> str:
    """Loads `library` in a worker, as the adapter does, without connecting to an arm;
    returns a line saying it is usable, or raises `ArmError` saying why not (a missing
    file, a function it lacks, a symbol it needs that no linked object defines)."""
    worker = KNIProcess(library)
    worker.close()
    return f"ok: {library} loads and defines the {len(SIGNATURES)} functions the adapter binds"


def main(argv: Sequence[str]) -> int:
    """`python -m jaxcur.robot.backends.kni --check LIBRARY`: `check`, exit code 1 if the
    library is unusable. `... LIBRARY FD` is the worker (started by `KNIProcess`)."""
    if len(argv) == 2 and argv[0] == "--check":
        try:
            print(check(argv[1]))
        except ArmError as error:
            print(f"not usable: {error}", file=sys.stderr)
            return 1
        return 0
    if len(argv) != 2 or not argv[1].isdigit():
        print("usage: python -m jaxcur.robot.backends.kni --check LIBRARY", file=sys.stderr)
        return 2
    serve(argv[0], int(argv[1]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
