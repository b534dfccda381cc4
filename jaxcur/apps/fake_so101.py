"""A fake SO-101 servo bus: six STS3215 servos (ids 1-6) on a pseudo-terminal, for work with
no arm.

    jaxcur-fake-so101                                  # prints the port, serves until Ctrl-C
    jaxcur-fake-so101 --calibration my_follower.json   # the servos hold this calibration
    jaxcur-fake-so101 --speed 2000                     # ticks per second

Prints the port's path (`/dev/pts/N`) as its first line: open it as a real arm's
`/dev/ttyACM0` (`FeetechBus.open(path)`). Each servo moves toward its goal at `--speed`
(`jaxcur.robot.simtools.fake_feetech.KinematicServo`). With `--calibration` (a file of
`lerobot-calibrate`), the servos hold its homing offsets and ranges and start at the middle
of each range. Exit code 130 after Ctrl-C, 2 for a bad argument or calibration file.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from jaxcur.apps.cli import argument_parser, fail
from jaxcur.apps.launch import INTERRUPTED

PROG = "jaxcur-fake-so101"


def speed(text: str) -> float:
    """An argparse type: ticks per second, a number > 0."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: expected ticks/s > 0")
    return value


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argument_parser(PROG, __doc__)
    parser.add_argument(
        "--calibration",
        type=Path,
        help="a calibration file of lerobot-calibrate for the servos to hold",
    )
    parser.add_argument(
        "--speed", type=speed, default=1000.0, help="ticks per second (default: 1000)"
    )
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)

    from jaxcur.core.checks import ConfigError
    from jaxcur.robot.backends.feetech_calibration import load_calibration
    from jaxcur.robot.simtools.fake_feetech import FakeFeetechBus, so101_servos

    try:
        calibration = load_calibration(args.calibration) if args.calibration else None
    except ConfigError as error:
        return fail(str(error))
    servos = so101_servos(calibration, speed=args.speed)
    with FakeFeetechBus(servos, calibration=calibration) as bus:
        print(bus.port, flush=True)
        try:
            while True:
                signal.pause()
        except KeyboardInterrupt:
            print("interrupted (Ctrl-C): the fake bus is closed", file=sys.stderr)
            return INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
