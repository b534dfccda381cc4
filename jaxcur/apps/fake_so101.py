"""A fake SO-101 servo bus: six STS3215 servos (ids 1-6) on a pseudo-terminal, for work with
no arm; with `--physics`, a whole simulated SO-101 rig that jaxcur-play drives as a real one.

    jaxcur-fake-so101                                  # prints the port, serves until Ctrl-C
    jaxcur-fake-so101 --calibration my_follower.json   # the servos hold this calibration
    jaxcur-fake-so101 --speed 2000                     # ticks per second
    MUJOCO_GL=egl jaxcur-fake-so101 --physics rig/     # a MuJoCo SO-101 and its camera

Prints the port's path (`/dev/pts/N`) as its first line: open it as a real arm's
`/dev/ttyACM0` (`FeetechBus.open(path)`). Each servo moves toward its goal at `--speed`
(`jaxcur.robot.simtools.fake_feetech.KinematicServo`). With `--calibration` (a file of
`lerobot-calibrate`), the servos hold its homing offsets and ranges and start at the middle
of each range.

`--physics DIR` serves the stand-in's MuJoCo SO-101 instead, standing where
configs/robot/so101.yaml has the real one (`jaxcur.robot.simtools.so101_world`): the bus
drives its servos, its overhead camera answers at an HTTP snapshot URL, and DIR receives the
servos' calibration (`follower.json`) and the camera's (`calibration.json`). The second line
printed is the jaxcur-play command that plays on it (`robot=so101` and the overrides that
name the port, the files and the camera). Exit code 130 after Ctrl-C, 2 for a bad argument
or calibration file.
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
        "--speed", type=speed, default=None, help="ticks per second (default: 1000)"
    )
    parser.add_argument(
        "--physics",
        type=Path,
        metavar="DIR",
        help="serve a MuJoCo SO-101 and its camera; its calibration files go into DIR",
    )
    args = parser.parse_args(argv)
    if args.physics is not None:
        for option in ("calibration", "speed"):
            if getattr(args, option) is not None:
                parser.error(
                    f"--{option} is not allowed with --physics: the simulated arm moves at "
                    "its servos' own speed and writes its own calibration (DIR/follower.json)"
                )
        if args.physics.exists() and not args.physics.is_dir():
            parser.error(f"--physics {str(args.physics)!r}: expected a directory")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)

    from jaxcur.core.checks import ConfigError
    from jaxcur.robot.backends.feetech_calibration import load_calibration
    from jaxcur.robot.simtools.fake_feetech import FakeFeetechBus, so101_servos

    if args.physics is not None:
        return physics(args.physics)
    try:
        calibration = load_calibration(args.calibration) if args.calibration else None
    except ConfigError as error:
        return fail(str(error))
    servos = so101_servos(calibration, speed=args.speed or 1000.0)
    with FakeFeetechBus(servos, calibration=calibration) as bus:
        print(bus.port, flush=True)
        return serve("the fake bus is closed")


def serve(closing: str) -> int:
    """Waits for Ctrl-C (or SIGTERM), then says `closing`."""
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        while True:
            signal.pause()
    except KeyboardInterrupt:
        print(f"interrupted (Ctrl-C): {closing}", file=sys.stderr)
        return INTERRUPTED


def physics(directory: Path) -> int:
    """`--physics DIR`: the simulated rig, until Ctrl-C."""
    import shlex

    from jaxcur.apps.launch import quiet_libraries
    from jaxcur.robot.simtools.so101_world import SO101World

    quiet_libraries()
    with SO101World(directory) as world:
        command = ["jaxcur-play", "robot=so101", *world.overrides()]
        print(world.port, flush=True)
        print(" ".join(shlex.quote(part) for part in command), flush=True)
        code = serve("the simulated SO-101, its bus and its camera are closed")
        if world.interventions:
            print(
                f"the person at the rig laid {len(world.interventions)} blocks flat",
                file=sys.stderr,
            )
        return code


if __name__ == "__main__":
    sys.exit(main())
