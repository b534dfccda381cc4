"""The curious robot at play (paper §IV-B): the 12-step loop of §III-B.

    python experiments/play.py                                   # 150 interactions, sim
    python experiments/play.py interactions=40 seed=3 hydra.run.dir=results/play/run3
    python experiments/play.py hydra.run.dir=results/play/run3 resume=true   # continue
    python experiments/play.py faults.rate=0.1                   # inject faults (sim)
    python experiments/play.py robot=katana robot.calibration=calibration.json

Writes into the run directory: interactions.parquet (one row per interaction),
checkpoint.npz (learner, world model, physics; no pickles), calibration.json, fig6.png,
fig7.png, frames/*.png (overlays), play.mp4, summary.json and config.yaml. The last line
printed is a JSON object with the run's figures (host compute and wall time per
interaction). Exit code 2: a bad config value; 3: a clean stop on an unhandled fault
(resume with resume=true).
"""

from __future__ import annotations

import json
import logging
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2
import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from jaxcur import results
from jaxcur.config import AgentConfig, ConfigError, _build
from jaxcur.robot.faults import FaultConfig
from jaxcur.robot.motor import MotorConfig
from jaxcur.robot.opencv_camera import OpenCVCamera
from jaxcur.robot.play import PlayConfig, Player, PlayStoppedError, read_log
from jaxcur.robot.report import VideoWriter, injected_counts, write_report
from jaxcur.robot.rigs import katana_rig, sim_rig
from jaxcur.robot.safety import SafetyConfig
from jaxcur.robot.seams import CameraError

log = logging.getLogger("play")
TOP_KEYS = {
    "robot",
    "interactions",
    "seed",
    "method",
    "resume",
    "retries",
    "video",
    "frames",
    "progress",
    "agent",
    "motor",
    "safety",
    "faults",
}
SEGMENT = 10  # interactions per video segment: a crash loses at most this much video


def _typed(cls: type, raw: Any, prefix: str) -> Any:
    """`jaxcur.config._build`, with a value of the wrong type (a TypeError) as a ConfigError."""
    try:
        return _build(cls, raw, prefix)
    except TypeError as error:
        raise ConfigError(f"{prefix}: {error}") from None


def play_config(cfg: DictConfig) -> PlayConfig:
    """The typed, validated config (errors name the key and value)."""
    raw = OmegaConf.to_container(cfg, resolve=True)
    unknown = sorted(set(raw) - TOP_KEYS)
    if unknown:
        raise ConfigError(f"unknown config key {unknown[0]!r}: allowed {sorted(TOP_KEYS)}")
    faults = raw["faults"]
    if isinstance(faults, Mapping):
        faults = {**faults, "kinds": tuple(faults.get("kinds", ()))}
    return PlayConfig(
        interactions=raw["interactions"],
        seed=raw["seed"],
        method=raw["method"],
        retries=raw["retries"],
        agent=_typed(AgentConfig, raw["agent"], "agent"),
        motor=_typed(MotorConfig, raw["motor"], "motor"),
        safety=_typed(SafetyConfig, raw["safety"], "safety"),
        faults=_typed(FaultConfig, faults, "faults"),
    )


class _Video:
    """play.mp4 from segments of SEGMENT interactions, each closed (atomically) in turn."""

    def __init__(self, run_dir: Path, enabled: bool) -> None:
        self.dir, self.enabled, self.writer = run_dir / "video", enabled, None

    def frame(self, step: int, image: np.ndarray) -> None:
        if not self.enabled:
            return
        if self.writer is None:
            self.writer = VideoWriter(self.dir / f"{step:05d}.mp4")
        self.writer.append(image)

    def interaction_done(self, step: int) -> None:
        if self.writer is not None and step % SEGMENT == 0:
            self.close()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None

    def join(self, out: Path) -> int:
        """Concatenates the segments into `out`; returns the number of frames."""
        parts = sorted(self.dir.glob("*.mp4")) if self.dir.exists() else []
        if not parts:
            return 0
        with VideoWriter(out) as writer:
            for part in parts:
                with OpenCVCamera(part) as segment:
                    while True:
                        try:
                            writer.append(segment.snapshot())
                        except CameraError:  # the segment's end
                            break
            return writer.frames_written


@hydra.main(version_base=None, config_path="../configs", config_name="play")
def main(cfg: DictConfig) -> None:
    try:
        config = play_config(cfg)
        robot = OmegaConf.to_container(cfg.robot, resolve=True)
        if robot.get("kind") not in ("sim", "katana"):
            raise ConfigError(f"robot.kind={robot.get('kind')!r}: expected 'sim' or 'katana'")
    except ConfigError as error:
        print(f"config error: {error}", file=sys.stderr)
        sys.exit(2)
    run_dir = Path(HydraConfig.get().run.dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        rig = sim_rig(robot, config, run_dir) if robot["kind"] == "sim" else katana_rig(robot)
    except ConfigError as error:
        print(f"config error: {error}", file=sys.stderr)
        sys.exit(2)
    video = _Video(run_dir, bool(cfg.video))
    frames_dir = run_dir / "frames"
    wanted = set(cfg.frames)

    def on_frame(image: np.ndarray) -> None:
        video.frame(player.step, image)
        if player.step in wanted:
            frames_dir.mkdir(exist_ok=True)
            n = len(list(frames_dir.glob(f"{player.step:04d}_*.png")))
            name = frames_dir / f"{player.step:04d}_{n}.png"
            cv2.imwrite(str(name), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))

    player = Player(config, rig, run_dir, on_frame=on_frame)
    text = OmegaConf.to_yaml(cfg)
    results.write_atomic(run_dir / "config.yaml", lambda tmp: tmp.write_text(text))

    def progress(step: int, row: dict) -> None:
        video.interaction_done(step)
        if cfg.progress:
            outcome = "stable" if row["stable"] else "falling"
            log.info(
                "%d/%d s=%d a=%d %s P=%.2f faults=%d interventions=%d host=%.1f ms wall=%.2f s",
                step,
                config.interactions,
                row["state"],
                row["action"],
                outcome,
                row["prediction"],
                row["n_faults"],
                row["n_interventions"],
                row["host_ms"],
                row["wall_s"],
            )

    try:
        player.start(resume=bool(cfg.resume))
        player.run(progress)
    except PlayStoppedError as stop:
        video.close()
        print(f"stopped: {stop}", file=sys.stderr)
        sys.exit(3)
    except FileExistsError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    video.close()
    frame = read_log(run_dir)
    summary = write_report(run_dir, frame, config.seed, faults_injected=injected_counts(frame))
    if cfg.video:
        video.join(run_dir / "play.mp4")
    figures = {
        "interactions": len(frame),
        "host_ms_median": summary["host_ms_median"],
        "wall_s_median": summary["wall_s_median"],
        "stable_rate": summary.get("stable_rate"),
        "faults": summary["faults"]["total"],
        "interventions": summary["interventions"]["total"],
    }
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
