"""The SO-101's rig: the arm on its Feetech bus and an OpenCV camera, with a calibration from
file; and the dry run (connect, check, park, open and close the empty gripper) that moves no
block. Nothing here imports MuJoCo.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from jaxcur.config import from_mapping
from jaxcur.core.checks import fail
from jaxcur.robot.backends.opencv_camera import CameraConfig
from jaxcur.robot.backends.sim_arms import MOUNTS, clearance
from jaxcur.robot.backends.so101 import SO101Arm, SO101Config, unreachable
from jaxcur.robot.geometry import COLOURS
from jaxcur.robot.kinematics import so101
from jaxcur.robot.play import Rig
from jaxcur.robot.rigs import kind_of, table_calibration
from jaxcur.robot.seams import ArmError


def so101_rig(robot: Mapping[str, Any], connect: bool = True) -> Rig:
    """A real SO-101 on its serial bus and an OpenCV camera, with a calibration from file.
    `connect` false leaves the arm unconnected; connected, it is parked out of the camera's
    view (where a stop mid-move left it, it hides blocks from a resumed run). The safety
    monitor keeps the room its fingers need (`Rig.clearance`) as the stand-in's SO-101
    models them (`sim_arms.clearance`): open fingers wider than the ideal gripper's."""
    calibration = table_calibration(robot)
    config = from_mapping(SO101Config, robot.get("so101"), "so101")
    arm = SO101Arm(config)  # reads the servos' calibration file: a ConfigError before opening
    camera = from_mapping(CameraConfig, robot.get("camera"), "robot.camera").open()
    if connect:
        arm.connect()
        arm.move_out_of_view()  # a run's first look (a resumed one's too) sees the table clear
    colours = tuple(robot.get("colours") or COLOURS)
    return Rig(camera, arm, calibration, colours, clearance=clearance(MOUNTS["so101"]))


def so101_dry_run(robot: Mapping[str, Any], power_off: bool = False) -> dict[str, Any]:
    """Connects the SO-101 (every servo answering, holding the calibration file, in its
    range), reads its joints and pose, parks, opens, closes and opens the empty gripper, and
    lists the workspace's corners it cannot reach top-down within this arm's joint limits;
    no block is moved and no camera or camera calibration is needed. Torque stays on unless
    `power_off` (`SO101Arm.shutdown`: support the arm). Returns what it saw.

    ArmError if the empty gripper stops short of closed as if it held a block (then
    `so101.gripper_closed` or `grasp_margin` do not fit this gripper)."""
    if kind_of(robot) != "so101":
        fail("dry_run", True, "expected robot=so101: a dry run checks a real arm")
    config = from_mapping(SO101Config, robot.get("so101"), "so101")
    arm = SO101Arm(config)
    try:
        arm.connect()
        joints = arm.joints()
        before = arm.position()
        arm.move_out_of_view()
        arm.release()
        opened = arm.gripper()
        held = arm.grasp()
        closed = arm.gripper()
        if held:
            raise ArmError(
                f"the empty gripper stopped at {closed:.1f} %, more than so101.grasp_margin="
                f"{config.grasp_margin} short of so101.gripper_closed={config.gripper_closed}: "
                "as if it held a block; set them to this gripper (docs/robot.md)"
            )
        arm.release()
        workspace = config.workspace
        corners = [(x, y, z) for x in workspace.x for y in workspace.y for z in workspace.z]
        gaps = unreachable(corners, config.base, arm.limits)
        parked = arm.shutdown() if power_off else arm.position()
    finally:
        arm.close()
    return {
        "dry_run": "ok",
        "port": config.port,
        "calibration": f"held by every servo: {config.calibration}",
        "joints_before": {name: round(q, 4) for name, q in zip(so101.JOINTS, joints, strict=True)},
        "pose_before": [round(v, 4) for v in before],
        "parked": [round(v, 4) for v in parked],
        "gripper": {"open": round(opened, 1), "closed": round(closed, 1)},
        "unreachable": [[round(v, 4) for v in pose] for pose in gaps],
        "torque": "off" if power_off else "on",
    }
