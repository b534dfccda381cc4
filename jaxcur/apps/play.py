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
interaction). Exit code 2: a bad config value, or a run directory that holds another run
(checked before anything is written: a fresh run never replaces a log, resume=true
continues only the same config, where only `interactions` may grow) or an output that
could not be written; 3: a clean stop on an unhandled fault (resume with resume=true).
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2
import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from jaxcur import launch, store
from jaxcur.config import AgentConfig, ConfigError, _build, _is_int, check_bool
from jaxcur.numerics import NumericsError
from jaxcur.robot.faults import FaultConfig
from jaxcur.robot.motor import MotorConfig
from jaxcur.robot.play import PlayConfig, PlayStoppedError, Rig, open_player, read_log
from jaxcur.robot.report import VideoWriter, injected_counts, write_report
from jaxcur.robot.rigs import katana_rig, sim_rig
from jaxcur.robot.safety import SafetyConfig

log = logging.getLogger("play")
TOP_KEYS = {
    "robot",
    "interactions",
    "seed",
    "method",
    "plugins",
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
SEGMENTS = "video"  # the folder of the segments


def _typed(cls: type, raw: Any, prefix: str) -> Any:
    """`jaxcur.config._build`, with a value of the wrong type (a TypeError) as a ConfigError."""
    try:
        return _build(cls, raw, prefix)
    except TypeError as error:
        raise ConfigError(f"{prefix}: {error}") from None


def _plugins(value: Any) -> tuple[str, ...]:
    if not isinstance(value, list):
        raise ConfigError(f"plugins={value!r} is not allowed: expected a list of module names")
    return tuple(value)


def play_config(cfg: DictConfig) -> PlayConfig:
    """The typed, validated config (errors name the key and value)."""
    raw = OmegaConf.to_container(cfg, resolve=True)
    unknown = sorted(set(raw) - TOP_KEYS)
    if unknown:
        raise ConfigError(f"unknown config key {unknown[0]!r}: allowed {sorted(TOP_KEYS)}")
    return PlayConfig(
        interactions=raw["interactions"],
        seed=raw["seed"],
        method=raw["method"],
        plugins=_plugins(raw.get("plugins", [])),
        retries=raw["retries"],
        agent=_typed(AgentConfig, raw["agent"], "agent"),
        motor=_typed(MotorConfig, raw["motor"], "motor"),
        safety=_typed(SafetyConfig, raw["safety"], "safety"),
        faults=_typed(FaultConfig, raw["faults"], "faults"),
    )


class _Video:
    """play.mp4 from segments of SEGMENT interactions, each closed (atomically) in turn."""

    def __init__(self, enabled: bool) -> None:
        self.enabled, self.writer = enabled, None
        self.run: store.Run | None = None  # set once the run is open

    def frame(self, step: int, image: np.ndarray) -> None:
        if not self.enabled:
            return
        if self.writer is None:
            self.writer = VideoWriter(self.run.path(f"{SEGMENTS}/{step:05d}.mp4"))
        self.writer.append(image)

    def interaction_done(self, step: int) -> None:
        if self.writer is not None and step % SEGMENT == 0:
            self.close()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None

    def join(self, out: Path) -> int:
        """Concatenates the run's segments into `out`; returns the number of frames."""
        parts = sorted(name for name in self.run.files if name.startswith(f"{SEGMENTS}/"))
        if not parts:
            return 0
        with VideoWriter(out) as writer:
            for part in parts:
                capture = cv2.VideoCapture(str(self.run.dir / part))
                try:
                    while True:
                        ok, image = capture.read()
                        if not ok:
                            break
                        writer.append(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
                finally:
                    capture.release()
            return writer.frames_written


def write_frame(path: Path, image: np.ndarray) -> None:
    """Writes an RGB overlay frame as PNG; raises OSError naming `path` if OpenCV cannot."""
    if not cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path} (disk full, or the folder is gone?)")


def shown(cfg: DictConfig) -> tuple[bool, bool, bool, set[int]]:
    """(resume, video, progress, frames): the keys that only say how to start or show a run."""
    for key in ("resume", "video", "progress"):
        check_bool(key, cfg[key])
    frames = OmegaConf.to_container(cfg.frames) if OmegaConf.is_list(cfg.frames) else cfg.frames
    if not isinstance(frames, list) or not all(_is_int(k) and k >= 0 for k in frames):
        raise ConfigError(
            f"frames={frames!r} is not allowed: expected a list of interaction numbers >= 0"
        )
    return cfg.resume, cfg.video, cfg.progress, set(frames)


@hydra.main(version_base=None, config_path="../configs", config_name="play")
def main(cfg: DictConfig) -> None:
    with launch.job():
        try:
            config = play_config(cfg)
            resume, video_on, show_progress, wanted = shown(cfg)
            robot = OmegaConf.to_container(cfg.robot, resolve=True)
            if robot.get("kind") not in ("sim", "katana"):
                raise ConfigError(f"robot.kind={robot.get('kind')!r}: expected 'sim' or 'katana'")
        except ConfigError as error:
            launch.stop(f"config error: {error}")
        run_dir = Path(HydraConfig.get().run.dir)
        play(cfg, config, robot, run_dir, resume, video_on, show_progress, wanted)


def play(
    cfg: DictConfig,
    config: PlayConfig,
    robot: dict,
    run_dir: Path,
    resume: bool,
    video_on: bool,
    show_progress: bool,
    wanted: set[int],
) -> None:
    """Opens the run (checked against what `run_dir` holds), plays, and writes the report."""
    video = _Video(video_on)

    def make_rig(calibration: Path) -> Rig:
        if robot["kind"] == "sim":
            return sim_rig(robot, config, calibration)
        return katana_rig(robot)

    def on_frame(image: np.ndarray) -> None:
        video.frame(player.step, image)
        if player.step in wanted:
            n = sum(name.startswith(f"frames/{player.step:04d}_") for name in player.writer.files)
            write_frame(player.writer.path(f"frames/{player.step:04d}_{n}.png"), image)

    try:
        player = open_player(run_dir, config, robot, resume, make_rig, on_frame)
    except (store.RunRefusedError, store.CorruptRunError) as error:
        launch.stop(str(error))
    except ConfigError as error:
        launch.stop(f"config error: {error}")
    if player is None:
        log.info("%s already holds this finished run; nothing to do", run_dir)
        return
    video.run = player.writer
    player.writer.write_text("config.yaml", OmegaConf.to_yaml(cfg))

    def progress(step: int, row: dict) -> None:
        video.interaction_done(step)
        if show_progress:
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
        player.run(progress)
        video.close()
        frame = read_log(run_dir)
        summary = write_report(
            run_dir,
            frame,
            config.seed,
            faults_injected=injected_counts(frame),
            path=player.writer.path,
        )
        if video_on:
            video.join(player.writer.path("play.mp4"))
        player.writer.finish(interactions_done=len(frame))
    except PlayStoppedError as stop:
        video.close()
        launch.stop(f"stopped: {stop} (resume with resume=true)", code=3)
    except (OSError, NumericsError, store.CorruptRunError) as error:
        video.close()
        launch.stop(f"{error}; the run stopped unfinished (resume with resume=true)")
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
