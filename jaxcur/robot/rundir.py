"""A play run's directory: its identity, and opening it fresh or to resume.

A run is identified by its typed `PlayConfig` and the robot section (`jaxcur.io.store`); a
fresh run never replaces another's log, and `resume=true` continues only the same config,
where only `interactions` may grow (`GROWS_ON_RESUME`).
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from jaxcur.core import signals
from jaxcur.io import store
from jaxcur.robot.checkpoint import CHECKPOINT_NAME, GROWS_ON_RESUME, fixed_identity
from jaxcur.robot.log import LOG_NAME
from jaxcur.robot.play import PlayConfig, Player, Rig

CALIBRATION_NAME = "calibration.json"
FRAMES = "frames"  # the overlay frames of chosen interactions (`frame_name`)
SEGMENTS = "video"  # play.mp4's segments, each closed after its interactions' checkpoint
OF_STEP = re.compile(rf"{FRAMES}/(?P<frame>\d+)_\d+\.png|{SEGMENTS}/(?P<segment>\d+)\.mp4")


def identity(config: PlayConfig, robot: Mapping[str, Any]) -> dict:
    """A play run's identity: its typed config and the robot section (`video`, `frames` and
    `progress` only show the run, `resume` only says how to start it)."""
    plain = signals.with_sources(dataclasses.asdict(config), [config.method])
    return store.identity("play", plain | {"robot": dict(robot)})


def open_player(
    run_dir: str | Path,
    config: PlayConfig,
    robot: Mapping[str, Any],
    resume: bool,
    make_rig: Callable[[Path], Rig],
    on_frame: Callable[[np.ndarray], None] | None = None,
) -> Player | None:
    """The started Player for a run in `run_dir`, after checking what the directory holds.

    The directory's lock (`store.lock`) is taken before anything is read: the started
    Player's writer holds it until the run finishes or stops; a second process is refused
    (`store.RunLockedError`, naming the holder). Nothing is written before every check has
    passed. A fresh run (`resume` false) starts in an empty directory, or where a run was
    killed before it logged anything (its files are removed first); a directory holding this
    finished run gives None. `resume` continues a run of the same identity, where only
    `interactions` may grow, from a checkpoint that belongs to its log (`Player.load`),
    after removing what a kill left (`_clear_after`); a finished run asked for the
    interactions it has gives None. A log without its checkpoint is refused either way,
    saying how to start over.

    Args:
      robot: the robot section as the run's identity records it (`rigs.recorded`).
      make_rig: builds the rig given the path of its calibration file (read if it exists,
        else made and written there).

    Raises:
      store.RunRefusedError: the directory holds another run, a log a fresh run would replace,
        a log without its checkpoint, no run to resume, or more interactions than asked
        for; the message says what to do.
      store.CorruptRunError: a file to resume from cannot be read, or the checkpoint does not
        belong to the log, naming it and how to recover.
    """
    run_dir = Path(run_dir)
    dir_lock = store.lock(run_dir)
    try:
        player = _open(run_dir, config, robot, resume, make_rig, on_frame, dir_lock)
    except BaseException:
        dir_lock.abandon()  # refused: the directory as it was, a killed run's lock included
        raise
    if player is None:
        dir_lock.abandon()
    return player


def _open(
    run_dir: Path,
    config: PlayConfig,
    robot: Mapping[str, Any],
    resume: bool,
    make_rig: Callable[[Path], Rig],
    on_frame: Callable[[np.ndarray], None] | None,
    dir_lock: store.DirectoryLock,
) -> Player | None:
    """`open_player` with the directory's lock `dir_lock` taken."""
    ident = identity(config, robot)
    state, marker = store.read_marker(run_dir)
    has_log, has_checkpoint = ((run_dir / name).exists() for name in (LOG_NAME, CHECKPOINT_NAME))
    if state == "running" and has_log and not has_checkpoint:  # one answer to either resume
        raise store.RunRefusedError(_lost_message(run_dir))
    if not resume:
        if state == "running" and has_log:
            raise store.RunRefusedError(
                f"{run_dir} holds an unfinished play run and its log; pass resume=true to "
                "continue it, or choose another run directory"
            )
        # a "finished" or "running" state always comes with its marker (`read_marker`)
        if state == "finished" and marker is not None and _extends(marker, ident):
            held = marker["config"]["interactions"]
            hint = (
                f"pass resume=true to extend it to {config.interactions}"
                if config.interactions > held
                else f"it cannot shrink to interactions={config.interactions}"
            )
            raise store.RunRefusedError(
                f"{run_dir} holds a finished play run of {held} interactions; {hint}, or "
                "choose another run directory"
            )
        writer = store.begin(run_dir, ident, dir_lock)
        if writer is None:
            return None
        player = Player(config, make_rig(writer.path(CALIBRATION_NAME)), run_dir, on_frame)
        player.start(writer)
        return player
    # a finished run's missing checkpoint is named by `store.verify` below
    if state != "finished" and (state != "running" or not has_checkpoint):
        raise store.RunRefusedError(
            f"resume=true, but {run_dir} holds no play run to resume (no {CHECKPOINT_NAME}); "
            "leave resume=false to start one"
        )
    assert marker is not None  # `read_marker` gives it for "running" and "finished"
    if not _extends(marker, ident) and not store.same_identity(marker, ident):
        saved, wanted = (fixed_identity(m) for m in (marker, ident))
        raise store.RunRefusedError(
            f"{run_dir} holds a play run of another config "
            f"({store.describe_difference(saved, wanted)}); resume=true continues only the "
            f"same config, where only {', '.join(GROWS_ON_RESUME)} may change"
        )
    if state == "finished":
        store.verify(run_dir)  # a finished run is continued only if its files are intact
    player = Player(config, make_rig(run_dir / CALIBRATION_NAME), run_dir, on_frame)
    player.load(ident)
    if state == "finished" and player.step == config.interactions:
        return None
    kept = _clear_after(run_dir, _manifest(marker), player.step)
    player.start(store.reopen(run_dir, {"files": kept}, ident, dir_lock))
    return player


def frame_name(step: int, index: int) -> str:
    """The `index`-th overlay frame of interaction `step` (0: the plan, 1: the outcome)."""
    return f"{FRAMES}/{step:04d}_{index}.png"


def segment_name(step: int) -> str:
    """The video segment that starts with interaction `step`."""
    return f"{SEGMENTS}/{step:05d}.mp4"


def _step_of(name: str) -> int | None:
    """The interaction a frame or a segment starts with (`frame_name`, `segment_name`);
    None for any other output."""
    found = OF_STEP.fullmatch(name)
    return None if found is None else int(found["frame"] or found["segment"])


def _manifest(marker: Mapping[str, Any]) -> list[str]:
    return list(marker["files"])  # a list while running, a mapping to records when finished


def _clear_after(run_dir: Path, files: list[str], step: int) -> list[str]:
    """Removes what a run killed in interaction `step` (its checkpoint's) or later left:
    the temporary files of unfinished writes and the frames and segments of those
    interactions (played again on resume, so never twice), and drops segments a kill lost
    (never closed). Returns the manifest without them."""
    for here, _, names in os.walk(run_dir):
        for name in names:
            if store.TEMPORARY.match(name):
                (Path(here) / name).unlink()
    kept = []
    for name in files:
        first = _step_of(name)
        path = run_dir / name
        if first is not None and (first >= step or not path.is_file()):
            path.unlink(missing_ok=True)
        else:
            kept.append(name)
    return kept


def _lost_message(run_dir: Path) -> str:
    """What to do with a run whose log is there but whose checkpoint is gone."""
    log_path = run_dir / LOG_NAME
    return (
        f"{run_dir} holds an unfinished play run's log {log_path} but no {CHECKPOINT_NAME} "
        "(deleted?): the learner, the world model and the physics state it resumes from are "
        "kept only there (the log does not hold them, so replaying it would not rebuild them "
        f"exactly), and a fresh run never replaces a log. To start over, move {log_path} "
        "away and run with resume=false (the run's other files are cleared), or choose "
        "another run directory"
    )


def _extends(marker: Mapping[str, Any], ident: Mapping[str, Any]) -> bool:
    """Whether `ident` is the run of `marker` with other `interactions`."""
    fixed = store.same_identity(fixed_identity(marker), fixed_identity(ident))
    return fixed and not store.same_identity(marker, ident)
