"""The stand-in's rig: the MuJoCo world, its camera and arm, calibrated from rendered board
views, with the stand-in's teacher hand (it reads the physics, on the world's side).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from jaxcur.config import from_mapping
from jaxcur.robot.backends.sim import Sim, SimArm, SimCamera, SimConfig, calibrate_sim
from jaxcur.robot.backends.sim_arms import clearance
from jaxcur.robot.backends.sim_articulated import ArticulatedSimArm
from jaxcur.robot.geometry import BLOCK_SIZE, spaced
from jaxcur.robot.pipeline.calibration import Calibration
from jaxcur.robot.play import PlayConfig, Rig
from jaxcur.robot.simtools.faults import FaultInjector


def sim_rig(robot: Mapping[str, Any], config: PlayConfig, calibration: str | Path) -> Rig:
    """The stand-in at the paper's start (§IV-B: blocks equally spaced, all on the floor),
    calibrated from rendered board views (saved to, and on resume read from, the file
    `calibration`, a run's `calibration.json`)."""
    knobs = {k: v for k, v in robot.items() if k != "kind"}
    sim = Sim(from_mapping(SimConfig, knobs, "robot"))
    camera = SimCamera(sim, seed=config.seed)
    arm: SimArm | ArticulatedSimArm = (
        SimArm(sim, seed=config.seed)
        if sim.mount is None
        else ArticulatedSimArm(sim, seed=config.seed)
    )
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
        clearance=0.0 if sim.mount is None else clearance(sim.mount),
    )


REACH_SLACK = 1e-6  # m: a block on the play area's edge, a block inside the box, is in reach


def tidy(
    sim: Sim,
    play_area: tuple[float, float],
    margin: float = 0.05,
    build_margin: float = BLOCK_SIZE,
) -> list[dict]:
    """The stand-in's teacher, on the world's side (the pipeline never calls into the truth):
    a block left leaning on an edge, thrown out of the play area, or out of the arm's reach
    is laid flat on free floor nearby, as the paper's human teacher would ("moved blocks the
    arm could not grasp", §IV-B). Returns the interventions.

    Out of reach is a centre less than `build_margin` inside the workspace's x, y: a block
    the arm can build on, whose top's placements (up to about half a block and a feature
    shift beyond its centre) lie in the workspace too. An articulated arm's workspace is
    little larger than its play area, and a tower left at its edge had most placements on it
    vetoed (docs/results.md, "Does the robot play the engine's game?")."""
    ax, ay = play_area
    ws = sim.workspace
    inset = build_margin - REACH_SLACK
    bx, by = (ws.x[0] + inset, ws.x[1] - inset), (ws.y[0] + inset, ws.y[1] - inset)
    events = []
    for colour in sim.colours:
        pose = sim.block_pose(colour)
        x, y, _ = pose.position
        out = abs(x) > ax + margin or abs(y) > ay + margin
        unreached = not (bx[0] <= x <= bx[1] and by[0] <= y <= by[1])
        if pose.upright and not out and not unreached:
            continue
        fx, fy = _free_spot(
            sim, colour, float(np.clip(x, -ax, ax)), float(np.clip(y, -ay, ay)), play_area
        )
        sim.set_block(colour, fx, fy, BLOCK_SIZE / 2)
        why = (
            "out of the play area"
            if out
            else ("out of the arm's reach" if unreached else "not lying flat")
        )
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


def _free_spot(
    sim: Sim, colour: str, x: float, y: float, play_area: tuple[float, float]
) -> tuple[float, float]:
    """The point nearest (x, y), on a spiral, in the play area and at least 1.6 blocks from
    every other block; (x, y) itself where there is none."""
    others = [sim.block_pose(c).position[:2] for c in sim.colours if c != colour]
    ax, ay = play_area
    for i in range(400):
        r, angle = 0.002 * i, 0.5 * i
        px, py = x + r * np.cos(angle), y + r * np.sin(angle)
        if abs(px) <= ax and abs(py) <= ay and spaced(px, py, others, 1.6):
            return float(px), float(py)
    return x, y
