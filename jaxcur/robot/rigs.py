"""Building the rigs the play loop drives: the MuJoCo stand-in, or a Katana and a camera."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from jaxcur.config import ConfigError
from jaxcur.robot.calibration import Calibration, calibrate_sim
from jaxcur.robot.faults import FaultInjector
from jaxcur.robot.katana import KatanaArm, KatanaConfig
from jaxcur.robot.opencv_camera import OpenCVCamera
from jaxcur.robot.play import PlayConfig, Rig
from jaxcur.robot.sim import BLOCK_SIZE, COLOURS, Sim, SimArm, SimCamera, SimConfig, spaced

SIM_KEYS = ("placement_noise", "image_noise", "light_jitter", "settle_time")


def sim_rig(robot: Mapping[str, Any], config: PlayConfig, calibration: str | Path) -> Rig:
    """The stand-in at the paper's start (§IV-B: blocks equally spaced, all on the floor),
    calibrated from rendered board views (saved to, and on resume read from, the file
    `calibration`, a run's `calibration.json`)."""
    extra = sorted(set(robot) - {"kind", *SIM_KEYS})
    if extra:
        raise ConfigError(f"unknown config key 'robot.{extra[0]}': allowed {list(SIM_KEYS)}")
    sim = Sim(SimConfig(**{k: robot[k] for k in SIM_KEYS if k in robot}))
    camera, arm = SimCamera(sim, seed=config.seed), SimArm(sim, seed=config.seed)
    path = Path(calibration)
    if path.exists():
        calibration = Calibration.from_json(path)
    else:
        calibration = calibrate_sim(sim)
        calibration.to_json(path)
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
        calibration,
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


def katana_rig(robot: Mapping[str, Any]) -> Rig:
    """A real Katana through KNI and an OpenCV camera, with a calibration from file."""
    path = robot.get("calibration")
    if not path or not Path(path).exists():
        raise ConfigError(
            f"robot.calibration={path!r}: expected the path of a calibration.json made with "
            "jaxcur.robot.calibration.calibrate (see README, Robot)"
        )
    camera_cfg = dict(robot.get("camera") or {})
    camera = OpenCVCamera(camera_cfg.get("source", 0), warmup=int(camera_cfg.get("warmup", 0)))
    arm = KatanaArm(KatanaConfig.from_dict(robot.get("katana") or {}))
    arm.connect()
    colours = tuple(robot.get("colours") or COLOURS)
    return Rig(camera, arm, Calibration.from_json(path), colours)
