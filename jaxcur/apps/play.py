"""The curious robot at play (paper §IV-B): the 12-step loop of §III-B.

    jaxcur-play                                                  # 150 interactions, sim
    jaxcur-play interactions=40 seed=3 hydra.run.dir=results/play/run3
    jaxcur-play hydra.run.dir=results/play/run3 resume=true      # continue
    jaxcur-play faults.rate=0.1                                  # inject faults (sim)
    jaxcur-play robot=katana robot.calibration=calibration.json
    jaxcur-play robot=katana dry_run=true                        # connect, check, park
    jaxcur-play robot=so101 dry_run=true robot.so101.calibration=NAME.json   # an SO-101

(`python experiments/play.py ...` runs the same from a checkout.) Writes into the run
directory: interactions.parquet (one row per interaction), checkpoint.npz (learner, world
model, physics; no pickles), calibration.json, fig6.png, fig7.png, frames/*.png (overlays),
play.mp4, summary.json and config.yaml. The last line printed is a JSON object with the
run's figures (host compute and wall time per interaction). Exit code 1: a key or a type
Hydra's schema (`PlayJob`) refuses; 2: a bad config value, or a run directory that holds
another run (checked before anything is written: a fresh run never replaces a log,
resume=true continues only the same config, where only `interactions` may grow, from a
checkpoint that can be read and belongs to its log; a log whose checkpoint is gone is
refused either way, saying how to start over) or an output that could not be written, or a
failed dry run; 3: a clean stop on an unhandled
fault, a failed arm included (resume with resume=true). The arm is never switched off on a
stop: a Katana or an SO-101 holds its position with its motors on (`power_off=true` parks
it and switches it off after a finished run or dry run).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from pathlib import Path
from typing import Any, cast

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2
import hydra
import numpy as np
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from jaxcur.apps import launch
from jaxcur.config import check_cache, from_mapping
from jaxcur.config.hydra import schema
from jaxcur.core.checks import ConfigError, check_bool, fail, is_int
from jaxcur.engine import compile_cache
from jaxcur.engine.numerics import NumericsError
from jaxcur.io import store
from jaxcur.io.files import write_atomic
from jaxcur.robot.log import Record, read_log
from jaxcur.robot.play import PlayConfig, PlayStoppedError, Rig
from jaxcur.robot.reporting.report import injected_counts, write_report
from jaxcur.robot.reporting.video import VideoWriter, read_video
from jaxcur.robot.rigs import ARMS, kind_of, make_rig, play_area, recorded
from jaxcur.robot.rigs import dry_run as arm_dry_run
from jaxcur.robot.rundir import SEGMENTS, frame_name, open_player, segment_name
from jaxcur.robot.seams import ArmError

log = logging.getLogger("play")
SEGMENT = 10  # interactions per video segment: a crash loses at most this much video


@dataclasses.dataclass(frozen=True)
class PlayJob(PlayConfig):
    """The entry point's config (configs/play.yaml): a `PlayConfig`, the robot section and
    the keys that only say how to start or show a run. Registered as Hydra's schema
    `play_schema`, so a wrong key or type is refused at compose time; the ranges are checked
    when it is built (`parse`)."""

    robot: dict[str, Any] = dataclasses.field(default_factory=dict)  # configs/robot/*.yaml
    # null: the robot's (`rigs.play_area`: the stand-in's arm's, or the paper's 0.14 x 0.10)
    play_area: tuple[float, float] | None = None  # type: ignore[assignment]
    resume: bool = False  # true: continue the run in hydra.run.dir where it stopped
    video: bool = True  # write play.mp4 (camera frames with overlays)
    frames: tuple[int, ...] = (0, 1, 2, 50, 100, 149)  # interactions whose overlays go to PNG
    progress: bool = True  # log one line per interaction
    compile_cache: str = "auto"  # JAX's persistent compile cache (jaxcur.engine.compile_cache)
    dry_run: bool = False  # a real arm: connect, check, read the pose, park; no play
    power_off: bool = False  # a real arm: after a finished run or dry run, park, motors off

    def __post_init__(self) -> None:
        super().__post_init__()
        for key in ("resume", "video", "progress", "dry_run", "power_off"):
            check_bool(key, getattr(self, key))
        check_cache(self.compile_cache)
        if isinstance(self.frames, str) or not all(is_int(k) and k >= 0 for k in self.frames):
            fail("frames", self.frames, "expected a list of interaction numbers >= 0")
        play_area(self.robot)  # a robot.arm the stand-in lacks is named before any work
        if kind_of(self.robot) not in ARMS and (self.dry_run or self.power_off):
            key = "dry_run" if self.dry_run else "power_off"
            fail(key, True, f"expected robot={' or robot='.join(ARMS)}: it is for a real arm")

    @property
    def play(self) -> PlayConfig:
        """The run's own config (what its identity records, with the robot section), its
        play area the robot's unless given."""
        fields: dict[str, Any] = {
            f.name: getattr(self, f.name) for f in dataclasses.fields(PlayConfig)
        }
        fields["play_area"] = self.play_area or play_area(self.robot)
        return PlayConfig(**fields)


_SCHEMA = schema(PlayJob)
# The robot section is the backend's: its keys are checked by the backend's typed configs
# (`rigs.make_rig`) before any work, so it is open here: `robot.placement_noise=0.002` or
# `robot.katana.library=...` set a key the group's YAML leaves at its dataclass default.
OmegaConf.set_struct(_SCHEMA.robot, False)
ConfigStore.instance().store(name="play_schema", node=_SCHEMA)


def parse(cfg: DictConfig) -> PlayJob:
    """The typed, validated config (errors name the key and value)."""
    # a DictConfig's container is a dict with str keys
    return from_mapping(PlayJob, cast(dict[str, Any], OmegaConf.to_container(cfg, resolve=True)))


class _Video:
    """play.mp4 from segments of SEGMENT interactions, each closed (atomically) in turn.

    An interaction's frames reach its segment only once it is checkpointed
    (`interaction_done`), so a segment never holds an interaction a resume plays again."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.writer: VideoWriter | None = None
        self.pending: list[np.ndarray] = []  # the frames of the interaction under way
        self.run: store.Run | None = None  # set once the run is open

    def frame(self, image: np.ndarray) -> None:
        if self.enabled:
            self.pending.append(image)

    def interaction_done(self, step: int) -> None:
        """Interaction `step - 1` is checkpointed: its frames go into the segment."""
        if self.pending and self.writer is None:
            assert self.run is not None  # frames come only from a started run
            self.writer = VideoWriter(self.run.path(segment_name(step - 1)))
        for image in self.pending:
            assert self.writer is not None  # opened above
            self.writer.append(image)
        self.pending = []
        if self.writer is not None and step % SEGMENT == 0:
            self.close()

    def close(self) -> None:
        """Closes the segment; frames of an interaction not done are dropped."""
        self.pending = []
        if self.writer is not None:
            self.writer.close()
            self.writer = None

    def join(self, out: Path) -> int:
        """Concatenates the run's segments into `out`; returns the number of frames."""
        assert self.run is not None  # set once the run is open
        parts = sorted(name for name in self.run.files if name.startswith(f"{SEGMENTS}/"))
        if not parts:
            return 0
        with VideoWriter(out) as writer:
            for part in parts:
                for image in read_video(self.run.dir / part):
                    writer.append(image)
            return writer.frames_written


def write_frame(path: Path, image: np.ndarray) -> None:
    """Writes an RGB overlay frame as PNG, atomically; raises OSError naming `path` if
    OpenCV cannot encode it or the file cannot be written."""
    ok, data = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"could not write {path}: OpenCV could not encode the frame as PNG")
    try:
        write_atomic(path, lambda tmp: tmp.write_bytes(data.tobytes()))
    except OSError as error:
        raise OSError(f"could not write {path} ({error})") from None


@hydra.main(version_base=None, config_path="../configs", config_name="play")
def main(cfg: DictConfig) -> None:
    launch.quiet_libraries()
    with launch.job():
        try:
            job = parse(cfg)
            compile_cache.enable(job.compile_cache)
        except ConfigError as error:
            launch.stop(f"config error: {error}")
        if job.dry_run:
            dry_run(job)
            return
        # the job's own directory: hydra.run.dir, or in a multirun the sweep's subdirectory
        play(cfg, job, Path(HydraConfig.get().runtime.output_dir))


def dry_run(job: PlayJob) -> None:
    """`dry_run=true`: the arm's dry run (`rigs.dry_run`), its result printed as one JSON
    line."""
    try:
        seen = arm_dry_run(job.robot, job.power_off)
    except ConfigError as error:
        launch.stop(f"config error: {error}")
    except ArmError as error:
        launch.stop(f"dry run failed: {error}")
    print(json.dumps(seen))


def play(cfg: DictConfig, job: PlayJob, run_dir: Path) -> None:
    """Opens the run (checked against what `run_dir` holds), plays, and writes the report."""
    config = job.play
    video = _Video(job.video)
    wanted = set(job.frames)

    def rig(calibration: Path) -> Rig:
        return make_rig(job.robot, config, calibration)

    shown: dict[int, int] = {}  # interaction -> its overlay frames shown so far

    def on_frame(image: np.ndarray) -> None:
        # frames come only from `player.run`, once the player is open and started
        assert player is not None and player.writer is not None
        video.frame(image)
        index = shown.get(player.step, 0)
        shown[player.step] = index + 1
        if player.step in wanted:  # named by interaction: one played again replaces them
            write_frame(player.writer.path(frame_name(player.step, index)), image)

    try:
        player = open_player(run_dir, config, recorded(job.robot), job.resume, rig, on_frame)
    except (store.RunRefusedError, store.CorruptRunError) as error:
        launch.stop(str(error))
    except ConfigError as error:
        launch.stop(f"config error: {error}")
    except ArmError as error:  # connecting the arm failed: nothing was played
        launch.stop(f"the arm failed: {error}")
    if player is None:
        log.info("%s already holds this finished run; nothing to do", run_dir)
        return
    writer = player.writer
    assert writer is not None  # `open_player` gives a started player
    log.info(
        "playing interactions %d..%d of %s into %s",
        player.step,
        config.interactions - 1,
        config.method,
        run_dir,
    )
    video.run = writer
    writer.write_text("config.yaml", OmegaConf.to_yaml(cfg))

    def progress(step: int, record: Record) -> None:
        video.interaction_done(step)
        if job.progress:
            outcome = "stable" if record.stable else "falling"
            log.info(  # counted as the log, the frames and the labels count: from 0
                "interaction %d (%d of %d done): s=%d a=%d %s P=%.2f faults=%d "
                "interventions=%d host=%.1f ms wall=%.2f s",
                record.step,
                step,
                config.interactions,
                record.state,
                record.action,
                outcome,
                record.prediction,
                len(record.faults),
                len(record.interventions),
                record.host_ms,
                record.wall_s,
            )

    try:
        player.run(progress)
        if job.power_off:
            player.rig.arm.shutdown()  # a real arm only (parse)
        video.close()
        frame = read_log(run_dir)
        summary = write_report(
            run_dir,
            frame,
            config.seed,
            faults_injected=injected_counts(frame),
            path=writer.path,
        )
        if job.video:
            video.join(writer.path("play.mp4"))
        writer.finish(interactions_done=len(frame))
    except PlayStoppedError as stop:
        video.close()
        launch.stop(f"stopped: {stop} (resume with resume=true)", code=3)
    except ArmError as error:  # only shutdown() raises here: the loop turns its own into stops
        video.close()
        launch.stop(f"power_off: {error}; the motors stay on", code=3)
    except (OSError, NumericsError, store.CorruptRunError) as error:
        video.close()
        launch.stop(f"{error}; the run stopped unfinished (resume with resume=true)")
    finally:
        player.rig.arm.close()  # a real arm's motors stay on: it holds where it is
        writer.close()  # a stopped run stays unfinished, its directory free to resume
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
