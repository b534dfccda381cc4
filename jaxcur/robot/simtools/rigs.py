"""Building the rigs the play loop drives: the MuJoCo stand-in, or a Katana and a camera.

The `robot` section of the play config (configs/robot/sim.yaml or katana.yaml) is a free
mapping whose `kind` picks the backend; the rest is built into that backend's typed
configs with `jaxcur.config.from_mapping`. The Katana's rig never imports MuJoCo: the sim
backend is imported inside `sim_rig` only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from jaxcur.config import from_mapping
from jaxcur.core.checks import ConfigError, fail
from jaxcur.robot.backends.katana import KatanaArm, KatanaConfig
from jaxcur.robot.backends.kni import KNI
from jaxcur.robot.backends.opencv_camera import CameraConfig
from jaxcur.robot.geometry import BLOCK_SIZE, COLOURS, spaced
from jaxcur.robot.pipeline.calibration import Calibration
from jaxcur.robot.play import PlayConfig, Rig

if TYPE_CHECKING:
    from jaxcur.robot.backends.sim import Sim

KINDS = ("sim", "katana")
# The keys a run's identity always records of each backend, at their defaults when not
# given: those the robot config files listed when play runs were first recorded, so that
# those runs still resume now that the files list only what differs from the defaults.
RECORDED_SIM = ("placement_noise", "image_noise", "light_jitter", "settle_time")
RECORDED_KATANA = ("library", "config_file", "ip_address")


def kind_of(robot: Mapping[str, Any]) -> str:
    """The backend the robot section names; ConfigError unless it is one of `KINDS`."""
    kind = robot.get("kind")
    if kind not in KINDS:
        fail("robot.kind", kind, f"expected one of {list(KINDS)}")
    return kind


def recorded(robot: Mapping[str, Any]) -> dict[str, Any]:
    """The robot section as a run's identity records it: the given keys over the defaults
    of the recorded keys (`RECORDED_SIM`, the camera and `RECORDED_KATANA`)."""
    robot = dict(robot)
    if kind_of(robot) == "sim":
        from jaxcur.robot.backends.sim import SimConfig

        defaults = SimConfig()
        return {"kind": "sim", **{k: getattr(defaults, k) for k in RECORDED_SIM}, **robot}
    katana = KatanaConfig()
    return {
        **robot,
        "camera": dataclasses.asdict(CameraConfig()) | dict(robot.get("camera") or {}),
        "katana": {k: getattr(katana, k) for k in RECORDED_KATANA}
        | dict(robot.get("katana") or {}),
    }


def make_rig(robot: Mapping[str, Any], config: PlayConfig, calibration: str | Path) -> Rig:
    """The rig the robot section names (`sim_rig` or `katana_rig`)."""
    if kind_of(robot) == "sim":
        return sim_rig(robot, config, calibration)
    return katana_rig(robot)


def sim_rig(robot: Mapping[str, Any], config: PlayConfig, calibration: str | Path) -> Rig:
    """The stand-in at the paper's start (§IV-B: blocks equally spaced, all on the floor),
    calibrated from rendered board views (saved to, and on resume read from, the file
    `calibration`, a run's `calibration.json`)."""
    from jaxcur.robot.backends.sim import Sim, SimArm, SimCamera, SimConfig, calibrate_sim
    from jaxcur.robot.simtools.faults import FaultInjector

    knobs = {k: v for k, v in robot.items() if k != "kind"}
    sim = Sim(from_mapping(SimConfig, knobs, "robot"))
    camera, arm = SimCamera(sim, seed=config.seed), SimArm(sim, seed=config.seed)
    path = Path(calibration)
    if path.exists():
        calib = Calibration.from_json(path)
    else:
        calib = calibrate_sim(sim)
        calib.to_json(path)
    injector = (
        FaultInjector(config.faults, sim, camera, arm, play_area=config.play_area)
        if config.faults.rate > 0
        else None
    )

    def teacher(colour: str, x: float, y: float) -> None:
        sim.set_block(colour, x, y, BLOCK_SIZE / 2)
        sim.settle()

    return Rig(
        camera,
        arm,
        calib,
        sim.colours,
        sim=sim,
        injector=injector,
        teacher=teacher,
        tidy=lambda: tidy(sim, config.play_area),
    )


def tidy(sim: Sim, play_area: tuple[float, float], margin: float = 0.05) -> list[dict]:
    """The stand-in's teacher, on the world's side (the pipeline never calls into the truth):
    a block left leaning on an edge, or thrown out of the play area, is laid flat on free
    floor nearby, as the paper's human teacher would. Returns the interventions."""
    ax, ay = play_area
    events = []
    for colour in sim.colours:
        pose = sim.block_pose(colour)
        x, y, _ = pose.position
        out = abs(x) > ax + margin or abs(y) > ay + margin
        if pose.upright and not out:
            continue
        fx, fy = _free_spot(sim, colour, float(np.clip(x, -ax, ax)), float(np.clip(y, -ay, ay)))
        sim.set_block(colour, fx, fy, BLOCK_SIZE / 2)
        why = "out of the play area" if out else "not lying flat"
        events.append(
            {
                "kind": "teacher_tidy",
                "block": colour,
                "why": why,
                "to": [round(fx, 4), round(fy, 4)],
            }
        )
    if events:
        sim.settle()
    return events


def _free_spot(sim: Sim, colour: str, x: float, y: float) -> tuple[float, float]:
    """The point nearest (x, y), on a spiral, at least 1.6 blocks from every other block."""
    others = [sim.block_pose(c).position[:2] for c in sim.colours if c != colour]
    for i in range(400):
        r, angle = 0.002 * i, 0.5 * i
        px, py = x + r * np.cos(angle), y + r * np.sin(angle)
        if spaced(px, py, others, 1.6):
            return float(px), float(py)
    return x, y


def katana_rig(robot: Mapping[str, Any], connect: bool = True, kni: KNI | None = None) -> Rig:
    """A real Katana through KNI and an OpenCV camera, with a calibration from file.

    `kni` runs the KNI calls (tests pass a `DirectKNI` on a fake); by default a worker
    process on the config's library. `connect` false leaves the arm unconnected."""
    path = robot.get("calibration")
    if not path or path == "???" or not Path(path).exists():
        raise ConfigError(
            f"robot.calibration={path!r}: expected the path of a calibration.json made with "
            "jaxcur.robot.pipeline.calibration.calibrate (see docs/robot.md)"
        )
    camera = from_mapping(CameraConfig, robot.get("camera"), "robot.camera").open()
    arm = KatanaArm(from_mapping(KatanaConfig, robot.get("katana"), "katana"), kni)
    if connect:
        arm.connect()
    colours = tuple(robot.get("colours") or COLOURS)
    return Rig(camera, arm, Calibration.from_json(path), colours)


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
