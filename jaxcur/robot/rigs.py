"""Building the rig the play loop drives from the config's `robot` section: its `kind`
picks the backend, whose own module builds the rig (`backends.sim_rig`, `backends.katana_rig`,
`backends.so101_rig`), and runs a real arm's dry run.

The section (configs/robot/sim.yaml, katana.yaml or so101.yaml) is a free mapping; the rest is
built into that backend's typed configs with `jaxcur.config.from_mapping`. The real arms' rigs
never import MuJoCo: the sim backend is imported only for `kind: sim` (its arms' mounts,
`sim_arms`, need no MuJoCo).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from jaxcur.core.checks import ConfigError, fail
from jaxcur.robot.backends.katana import KatanaConfig
from jaxcur.robot.backends.opencv_camera import CameraConfig
from jaxcur.robot.geometry import PLAY_AREA
from jaxcur.robot.pipeline.calibration import Calibration
from jaxcur.robot.play import PlayConfig, Rig

KINDS = ("sim", "katana", "so101")
ARMS = ("katana", "so101")  # the kinds that are real arms: a dry run checks one
# The keys a run's identity always records of each backend, at their defaults when not
# given: those the robot config files listed when play runs were first recorded, so that
# those runs still resume now that the files list only what differs from the defaults.
# The stand-in's `arm` is recorded too, but only where it is not "ideal": every run recorded
# before the articulated arms was the ideal arm's, and resumes as one.
RECORDED_SIM = ("placement_noise", "image_noise", "light_jitter", "settle_time", "arm")
RECORDED_KATANA = ("library", "config_file", "ip_address")


def kind_of(robot: Mapping[str, Any]) -> str:
    """The backend the robot section names; ConfigError unless it is one of `KINDS`."""
    kind = robot.get("kind")
    if kind not in KINDS:
        fail("robot.kind", kind, f"expected one of {list(KINDS)}")
    return kind


def recorded(robot: Mapping[str, Any]) -> dict[str, Any]:
    """The robot section as a run's identity records it: the given keys over the defaults
    of the recorded keys (`RECORDED_SIM`; a real arm's camera, and `RECORDED_KATANA`)."""
    robot = dict(robot)
    kind = kind_of(robot)
    if kind == "sim":
        from jaxcur.robot.backends.sim import SimConfig

        defaults = SimConfig()
        ident = {"kind": "sim", **{k: getattr(defaults, k) for k in RECORDED_SIM}, **robot}
        if ident["arm"] == "ideal":
            del ident["arm"]
        return ident
    robot["camera"] = dataclasses.asdict(CameraConfig()) | dict(robot.get("camera") or {})
    if kind == "katana":
        katana = KatanaConfig()
        robot["katana"] = {k: getattr(katana, k) for k in RECORDED_KATANA} | dict(
            robot.get("katana") or {}
        )
    return robot


def table_calibration(robot: Mapping[str, Any]) -> Calibration:
    """A real rig's camera calibration, from the file `robot.calibration` names."""
    path = robot.get("calibration")
    if not path or path == "???" or not Path(path).exists():
        raise ConfigError(
            f"robot.calibration={path!r}: expected the path of a calibration.json made with "
            "jaxcur.robot.pipeline.calibration.calibrate (see docs/robot.md)"
        )
    return Calibration.from_json(path)


def play_area(robot: Mapping[str, Any]) -> tuple[float, float]:
    """The play area (|x|, |y| limits, metres) a run on this robot uses unless the config
    names one: the stand-in's articulated arm's (`sim_arms.MOUNTS`), or the paper's
    (`geometry.PLAY_AREA`). ConfigError for an arm the stand-in does not have."""
    if kind_of(robot) == "sim":
        from jaxcur.robot.backends.sim_arms import ARMS, MOUNTS

        arm = robot.get("arm", "ideal")
        if arm not in ARMS:
            fail("robot.arm", arm, f"expected one of {list(ARMS)}")
        if arm in MOUNTS:
            return MOUNTS[arm].play_area
    return PLAY_AREA


def make_rig(robot: Mapping[str, Any], config: PlayConfig, calibration: str | Path) -> Rig:
    """The rig the robot section names (`backends.sim_rig`, `backends.katana_rig` or
    `backends.so101_rig`). `calibration` is the run's copy of the camera's calibration: a
    real rig's is read from `robot.calibration` and written there when the run starts, and
    read from there when it resumes (the stand-in's is made from rendered board views)."""
    kind = kind_of(robot)
    if kind == "sim":
        from jaxcur.robot.backends.sim_rig import sim_rig

        return sim_rig(robot, config, calibration)
    path = Path(calibration)
    if path.exists():  # a resumed run keeps the calibration it started with
        robot = {**robot, "calibration": str(path)}
    if kind == "katana":
        from jaxcur.robot.backends.katana_rig import katana_rig

        rig = katana_rig(robot)
    else:
        from jaxcur.robot.backends.so101_rig import so101_rig

        rig = so101_rig(robot)
    if not path.exists():  # the run records the calibration it plays with
        rig.calibration.to_json(path)
    return rig


def dry_run(robot: Mapping[str, Any], power_off: bool = False) -> dict[str, Any]:
    """The dry run of the real arm the robot section names (`katana_rig.katana_dry_run`,
    `so101_rig.so101_dry_run`): connect, check, park; what it saw."""
    kind = kind_of(robot)
    if kind not in ARMS:
        fail("dry_run", True, f"expected robot={' or robot='.join(ARMS)}: it checks a real arm")
    if kind == "katana":
        from jaxcur.robot.backends.katana_rig import katana_dry_run

        return katana_dry_run(robot, power_off)
    from jaxcur.robot.backends.so101_rig import so101_dry_run

    return so101_dry_run(robot, power_off)
