"""The Katana's rig: the arm through KNI and an OpenCV camera, with a calibration from file;
and the dry run (connect, check, park) that moves no block.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from jaxcur.config import from_mapping
from jaxcur.core.checks import fail
from jaxcur.robot.backends.katana import KatanaArm, KatanaConfig
from jaxcur.robot.backends.kni import KNI
from jaxcur.robot.backends.opencv_camera import CameraConfig
from jaxcur.robot.geometry import COLOURS
from jaxcur.robot.play import Rig
from jaxcur.robot.rigs import kind_of, table_calibration


def katana_rig(robot: Mapping[str, Any], connect: bool = True, kni: KNI | None = None) -> Rig:
    """A real Katana through KNI and an OpenCV camera, with a calibration from file.

    `kni` runs the KNI calls (tests pass a `DirectKNI` on a fake); by default a worker
    process on the config's library. `connect` false leaves the arm unconnected."""
    calibration = table_calibration(robot)
    camera = from_mapping(CameraConfig, robot.get("camera"), "robot.camera").open()
    arm = KatanaArm(from_mapping(KatanaConfig, robot.get("katana"), "katana"), kni)
    if connect:
        arm.connect()
    colours = tuple(robot.get("colours") or COLOURS)
    return Rig(camera, arm, calibration, colours)


def katana_dry_run(
    robot: Mapping[str, Any], power_off: bool = False, kni: KNI | None = None
) -> dict[str, Any]:
    """Connects the Katana (calibrating it, or checking it is calibrated), checks the
    gripper, reads the pose, parks and reads the pose back; no block is moved and no
    camera or calibration is needed. The motors stay on unless `power_off`
    (`KatanaArm.shutdown`). Returns what it saw."""
    if kind_of(robot) != "katana":
        fail("dry_run", True, "expected robot=katana: a dry run checks a real arm")
    config = from_mapping(KatanaConfig, robot.get("katana"), "katana")
    arm = KatanaArm(config, kni)
    try:
        arm.connect()
        before = arm.position()
        if power_off:
            parked = arm.shutdown()
        else:
            arm.move_out_of_view()
            parked = arm.position()
    finally:
        arm.close()
    return {
        "dry_run": "ok",
        "ip_address": config.ip_address,
        "calibrated": "by connect" if config.calibrate else "checked against encoder_ranges",
        "pose_before": [round(v, 4) for v in before],
        "parked": [round(v, 4) for v in parked],
        "motors": "off" if power_off else "on",
    }
