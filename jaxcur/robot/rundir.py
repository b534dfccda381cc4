"""A play run's directory: its identity, and opening it fresh or to resume.

A run is identified by its typed `PlayConfig` and the robot section (`jaxcur.io.store`); a
fresh run never replaces another's log, and `resume=true` continues only the same config,
where only `interactions` may grow (`GROWS_ON_RESUME`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from jaxcur.core import signals
from jaxcur.io import store
from jaxcur.robot.checkpoint import CHECKPOINT_NAME
from jaxcur.robot.log import LOG_NAME
from jaxcur.robot.play import PlayConfig, Player, Rig

CALIBRATION_NAME = "calibration.json"
GROWS_ON_RESUME = ("interactions",)  # the one key a resumed run may change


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
    passed. A fresh run (`resume` false) starts in
    an empty directory, or where a run was killed before it logged anything (its files are
    removed first); a directory holding this finished run gives None. `resume` continues a
    run of the same identity, where only `interactions` may grow; a finished run asked for
    the interactions it has gives None.

    Args:
      robot: the robot section as the run's identity records it (`rigs.recorded`).
      make_rig: builds the rig given the path of its calibration file (read if it exists,
        else made and written there).

    Raises:
      store.RunRefusedError: the directory holds another run, a log a fresh run would replace,
        no run to resume, or more interactions than asked for; the message says what to do.
      store.CorruptRunError: a file to resume from cannot be read, naming it.
    """
    run_dir = Path(run_dir)
    dir_lock = store.lock(run_dir)
    try:
        player = _open(run_dir, config, robot, resume, make_rig, on_frame, dir_lock)
    except BaseException:
        dir_lock.release()
        raise
    if player is None:
        dir_lock.release()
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
    if not resume:
        if state == "running" and (run_dir / LOG_NAME).exists():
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
    if state not in ("running", "finished") or not (run_dir / CHECKPOINT_NAME).exists():
        raise store.RunRefusedError(
            f"resume=true, but {run_dir} holds no play run to resume (no {CHECKPOINT_NAME}); "
            "leave resume=false to start one"
        )
    assert marker is not None  # `read_marker` gives it for "running" and "finished"
    if not _extends(marker, ident) and not store.same_identity(marker, ident):
        saved, wanted = (_fixed(m) for m in (marker, ident))
        raise store.RunRefusedError(
            f"{run_dir} holds a play run of another config "
            f"({store.describe_difference(saved, wanted)}); resume=true continues only the "
            f"same config, where only {', '.join(GROWS_ON_RESUME)} may change"
        )
    if state == "finished":
        store.verify(run_dir)  # a finished run is continued only if its files are intact
    player = Player(config, make_rig(run_dir / CALIBRATION_NAME), run_dir, on_frame)
    player.load()
    if state == "finished" and player.step == config.interactions:
        return None
    player.start(store.reopen(run_dir, marker, ident, dir_lock))
    return player


def _fixed(ident: Mapping[str, Any]) -> dict:
    """An identity without the keys that may grow on resume."""
    config = {k: v for k, v in ident["config"].items() if k not in GROWS_ON_RESUME}
    return {"kind": ident.get("kind"), "config": config}


def _extends(marker: Mapping[str, Any], ident: Mapping[str, Any]) -> bool:
    """Whether `ident` is the run of `marker` with other `interactions`."""
    return store.same_identity(_fixed(marker), _fixed(ident)) and not store.same_identity(
        marker, ident
    )
