"""A play run's directory: the log is never lost or mixed, and refusals write nothing."""

import importlib.util
import os
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from hydra import compose, initialize_config_dir

from jaxcur.apps import launch
from jaxcur.core.checks import ConfigError
from jaxcur.io import store
from jaxcur.robot.backends.sim_rig import sim_rig
from jaxcur.robot.checkpoint import CHECKPOINT_NAME
from jaxcur.robot.log import LOG_NAME, read_log
from jaxcur.robot.play import PlayConfig
from jaxcur.robot.rigs import recorded
from jaxcur.robot.rundir import open_player
from tests.entry import snapshot

from .test_play import ROOT, SIM, VOLATILE, jaxcur_play, play, started


@pytest.fixture(scope="module")
def killed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run that played 2 interactions and stopped without finishing (as if killed)."""
    run_dir = tmp_path_factory.mktemp("killed")
    play(run_dir, 2)
    assert store.read_marker(run_dir)[0] == "running"
    return run_dir


def test_a_fresh_run_refuses_a_directory_holding_a_log(killed: Path) -> None:
    before = snapshot(killed)
    with pytest.raises(store.RunRefusedError, match="resume=true"):
        started(PlayConfig(interactions=2, seed=1), killed)
    assert snapshot(killed) == before


def test_resume_under_another_config_names_the_differing_keys(killed: Path) -> None:
    before = snapshot(killed)
    config = PlayConfig(interactions=5, seed=2, method="random")
    with pytest.raises(store.RunRefusedError, match=r"method: 'curiosity' there, 'random' now"):
        started(config, killed, resume=True)
    with pytest.raises(store.RunRefusedError, match=r"seed: 1 there, 2 now"):
        started(config, killed, resume=True)
    assert snapshot(killed) == before


def test_a_second_play_run_into_a_live_runs_directory_is_refused(tmp_path: Path) -> None:
    """Before the lock, both ran and one log survived; now the second is refused at once,
    fresh or resuming, naming the live run, and the directory is the live run's."""
    live = started(PlayConfig(interactions=3, seed=1), tmp_path)
    live.interact()
    before = snapshot(tmp_path)
    for config, resume in ((PlayConfig(interactions=3, seed=1), True), (PlayConfig(), False)):
        with pytest.raises(
            store.RunLockedError, match=rf"in use by another run \(pid {os.getpid()}"
        ):
            started(config, tmp_path, resume)
    assert snapshot(tmp_path) == before
    live.run()
    live.rig.sim.close()
    live.writer.finish()
    assert len(read_log(tmp_path)) == 3 and store.verify(tmp_path)


def test_resume_without_a_checkpoint_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(store.RunRefusedError, match="no play run to resume"):
        started(PlayConfig(interactions=2), tmp_path, resume=True)
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def killed_entry_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run as `jaxcur-play interactions=2 seed=1` records it, stopped after 2 interactions
    without finishing."""
    run_dir = tmp_path_factory.mktemp("killed_entry")
    config, robot = PlayConfig(interactions=2, seed=1), recorded(SIM)
    player = open_player(run_dir, config, robot, False, lambda c: sim_rig(robot, config, c))
    player.run()
    player.rig.sim.close()
    return run_dir


def copy_of(run_dir: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(run_dir, tmp_path / run_dir.name))


def rewrite(path: Path, **changes: object) -> None:
    """Saves the checkpoint at `path` again with arrays replaced (None: removed)."""
    with np.load(path) as data:
        arrays = {name: data[name] for name in data.files} | changes
    np.savez(path, **{name: value for name, value in arrays.items() if value is not None})


@pytest.mark.parametrize(
    "damage", ["empty", "truncated", "garbage", "no physics", "meta not JSON", "meta a list"]
)
def test_a_damaged_checkpoint_stops_the_entry_point_naming_it(
    killed_entry_run: Path, tmp_path: Path, damage: str
) -> None:
    """Exit 2 and `error: <the checkpoint> ...`, no traceback, the directory unchanged (an
    empty file was an EOFError traceback, exit 1)."""
    run_dir = copy_of(killed_entry_run, tmp_path)
    path = run_dir / CHECKPOINT_NAME
    if damage == "no physics":
        rewrite(path, physics=None)
    elif damage.startswith("meta"):
        rewrite(path, meta=np.array("{step: 2" if damage == "meta not JSON" else "[2]"))
    else:
        data = {"empty": b"", "garbage": b"\x93NUMPY not quite"}
        path.write_bytes(data.get(damage, path.read_bytes()[:300]))
    before = snapshot(run_dir)
    done = jaxcur_play(
        "interactions=3",
        "seed=1",
        "resume=true",
        "video=false",
        "frames=[]",
        "progress=false",
        f"hydra.run.dir={run_dir}",
    )
    assert done.returncode == 2, done.stderr[-2000:]
    assert f"error: {path} cannot be " in done.stderr and "Traceback" not in done.stderr
    assert f"move {run_dir / LOG_NAME} away and run with resume=false" in done.stderr
    assert snapshot(run_dir) == before


def test_a_checkpoint_that_is_not_its_logs_is_refused(killed: Path, tmp_path: Path) -> None:
    """A checkpoint holds the hash of its run's identity and of the log rows it was written
    after; one copied from elsewhere is refused, saying what differs and how to recover
    (a finished run's checkpoint in a killed run resumed to a 2-row log said 5 done)."""
    config = PlayConfig(interactions=3, seed=1)
    longer = tmp_path / "longer"  # this config again, one interaction further
    play(longer, 3)
    seed_2 = tmp_path / "seed_2"
    play(seed_2, 1, seed=2)
    edited = copy_of(killed, tmp_path)  # its own checkpoint, a log row changed
    log = read_log(edited)
    log.loc[0, "prediction"] += 0.25
    log.to_parquet(edited / LOG_NAME, index=False)
    cases = [
        (killed, longer, "it holds 3 interactions and the log 2 rows"),
        (edited, edited, "the log's first 2 rows are not the ones it was written after"),
        (killed, seed_2, "it was written by a run of another config"),
    ]
    for log_of, checkpoint_of, why in cases:
        run_dir = tmp_path / f"{log_of.name}_with_{checkpoint_of.name}"
        shutil.copytree(log_of, run_dir)
        shutil.copy(checkpoint_of / CHECKPOINT_NAME, run_dir / CHECKPOINT_NAME)
        before = snapshot(run_dir)
        with pytest.raises(store.CorruptRunError) as error:
            started(config, run_dir, resume=True)
        message = str(error.value)
        assert message.startswith(
            f"{run_dir / CHECKPOINT_NAME} does not belong to this run's log "
            f"{run_dir / LOG_NAME}: {why}"
        ), message
        assert f"move {run_dir / LOG_NAME} away and run with resume=false" in message
        assert snapshot(run_dir) == before
    (run_dir / LOG_NAME).rename(tmp_path / "kept.parquet")  # as the message says
    player = play(run_dir, 1, seed=1)
    assert [record.step for record in player.rows] == [0] and len(read_log(run_dir)) == 1


def test_a_run_whose_checkpoint_is_gone_says_how_to_start_over(
    killed: Path, tmp_path: Path
) -> None:
    """One answer to resume=true and resume=false (they sent the user to each other): the
    learner, world model and physics are only in the checkpoint, so the log alone cannot
    be resumed exactly; moving the log away and starting over works."""
    run_dir = copy_of(killed, tmp_path)
    (run_dir / CHECKPOINT_NAME).unlink()
    before = snapshot(run_dir)
    messages = []
    for resume in (True, False):
        with pytest.raises(store.RunRefusedError) as error:
            started(PlayConfig(interactions=3, seed=1), run_dir, resume)
        messages.append(str(error.value))
    assert messages[0] == messages[1], messages
    assert f"but no {CHECKPOINT_NAME}" in messages[0]
    assert f"move {run_dir / LOG_NAME} away and run with resume=false" in messages[0]
    assert snapshot(run_dir) == before
    (run_dir / LOG_NAME).rename(tmp_path / "kept.parquet")
    player = play(run_dir, 1)
    assert [record.step for record in player.rows] == [0]
    assert store.read_marker(run_dir)[0] == "running"


def test_a_corrupt_checkpoint_is_named_and_the_log_stays(tmp_path: Path) -> None:
    play(tmp_path, 2)
    checkpoint = tmp_path / CHECKPOINT_NAME
    checkpoint.write_bytes(checkpoint.read_bytes()[:100])  # truncated
    before = snapshot(tmp_path)
    with pytest.raises(store.CorruptRunError, match=str(checkpoint)) as error:
        started(PlayConfig(interactions=3, seed=1), tmp_path, resume=True)
    assert "BadZipFile" in str(error.value) and str(tmp_path / LOG_NAME) in str(error.value)
    assert snapshot(tmp_path) == before
    assert len(read_log(tmp_path)) == 2


def test_a_finished_run_resumes_only_to_more_interactions(tmp_path: Path) -> None:
    player = play(tmp_path, 2)
    player.writer.finish()
    before = snapshot(tmp_path)
    for interactions, resume, message in (
        (1, False, "cannot shrink"),
        (3, False, "pass resume=true to extend it to 3"),
        (1, True, "holds 2 interactions, more than interactions=1"),
    ):
        with pytest.raises(store.RunRefusedError, match=message):
            started(PlayConfig(interactions=interactions, seed=1), tmp_path, resume)
        assert snapshot(tmp_path) == before
    assert started(PlayConfig(interactions=2, seed=1), tmp_path, resume=True) is None
    assert started(PlayConfig(interactions=2, seed=1), tmp_path) is None  # the same run
    player = play(tmp_path, 3, resume=True)
    assert [record.step for record in player.rows] == [0, 1, 2]
    assert store.read_marker(tmp_path)[0] == "running"  # until the extension finishes


def test_a_fresh_run_clears_a_run_killed_before_its_first_log_row(tmp_path: Path) -> None:
    config = PlayConfig(interactions=1, seed=1)
    started(config, tmp_path).rig.sim.close()  # calibrated and checkpointed, nothing logged
    (tmp_path / f".{LOG_NAME}.abc123.tmp").write_bytes(b"partial")  # killed writing row 0
    player = started(PlayConfig(interactions=1, seed=1, method="random"), tmp_path)
    player.rig.sim.close()
    held = [store.LOCK, "RUN.json", "calibration.json", CHECKPOINT_NAME]  # it runs there
    assert sorted(snapshot(tmp_path)) == held
    assert store.read_marker(tmp_path)[1]["config"]["method"] == "random"


def load_entry_point():
    return importlib.import_module("jaxcur.apps.play")


def test_a_frame_that_cannot_be_written_fails_the_run(tmp_path, monkeypatch, capsys) -> None:
    """OpenCV reports a failed encoding by its return value, not by raising."""
    entry = load_entry_point()
    monkeypatch.setattr(entry.cv2, "imencode", lambda *args: (False, None))
    monkeypatch.setattr(launch, "in_multirun", lambda: False)
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))
    with initialize_config_dir(str(ROOT / "configs"), version_base=None):
        cfg = compose("play", ["interactions=2", "frames=[0]", "video=false", "progress=false"])
    job = entry.parse(cfg)
    with pytest.raises(SystemExit) as stop:
        entry.play(cfg, job, tmp_path)
    assert stop.value.code == 2
    message = capsys.readouterr().err
    assert f"could not write {tmp_path / 'frames' / '0000_0.png'}" in message
    assert store.read_marker(tmp_path)[0] == "running"  # never marked finished


def test_write_frame_raises_naming_the_path(tmp_path: Path) -> None:
    entry = load_entry_point()
    (tmp_path / "gone").write_text("a file where the folder should be")
    missing = tmp_path / "gone" / "0000_0.png"
    with pytest.raises(OSError, match=f"could not write {missing}"):
        entry.write_frame(missing, np.zeros((4, 4, 3), np.uint8))
    entry.write_frame(tmp_path / "ok.png", np.zeros((4, 4, 3), np.uint8))
    assert cv2.imread(str(tmp_path / "ok.png")).shape == (4, 4, 3)


def test_play_refuses_an_alpha_float32_cannot_hold() -> None:
    from jaxcur.core.checks import ConfigError
    from jaxcur.core.params import AgentConfig

    with pytest.raises(ConfigError, match=r"agent\.alpha=1e-46.*float32"):
        PlayConfig(agent=AgentConfig(alpha=1e-46))


def test_play_stops_before_logging_a_step_past_the_exact_counts(tmp_path: Path) -> None:
    """A predictor count at float32's exact-integer limit (2^24 tries of a pair, out of reach
    of a real run, so set here) stops the loop unlogged."""
    from jaxcur.engine.numerics import NumericsError

    player = started(PlayConfig(interactions=3, seed=1), tmp_path)
    player.interact()
    state = player.agent_state
    counts = state.predictors.counts.at[0, 0].set(2.0**24)
    player.agent_state = state._replace(predictors=state.predictors._replace(counts=counts))
    try:
        with pytest.raises(
            NumericsError, match=r"float32 holds counts exactly only below 16777216"
        ):
            player.interact()
    finally:
        player.rig.sim.close()
    assert len(read_log(tmp_path)) == 1 and store.read_marker(tmp_path)[0] == "running"


@pytest.mark.parametrize("override", ["frames=7", "frames=[a]", "retries=many"])
def test_a_key_of_the_wrong_type_is_refused_at_compose(override: str) -> None:
    from hydra.errors import ConfigCompositionException

    load_entry_point()  # registers the schema
    with (
        initialize_config_dir(str(ROOT / "configs"), version_base=None),
        pytest.raises(ConfigCompositionException, match=re.escape(override.split("=")[0])),
    ):
        compose("play", [override])


@pytest.mark.parametrize(
    ("override", "named"),
    [
        ("resume=no", "resume='no'"),
        ("video=1", "video=1"),
        ("progress=maybe", "progress='maybe'"),
        ("frames=[1,-2]", "frames=[1, -2]"),
        ("+unknown=1", "unknown config key 'unknown'"),
    ],
)
def test_a_bad_presentation_value_is_refused_naming_it(override: str, named: str) -> None:
    entry = load_entry_point()
    with initialize_config_dir(str(ROOT / "configs"), version_base=None):
        cfg = compose("play", [override])
    with pytest.raises(ConfigError, match=re.escape(named)):
        entry.parse(cfg)


def test_the_composed_defaults_are_the_dataclass_defaults() -> None:
    """configs/play.yaml lists no value of its own: the run's config is PlayConfig()."""
    entry = load_entry_point()
    with initialize_config_dir(str(ROOT / "configs"), version_base=None):
        job = entry.parse(compose("play", []))
    assert job.play == PlayConfig() and job.robot == {"kind": "sim"}
    assert (job.resume, job.video, job.progress) == (False, True, True)


def test_a_robot_key_the_yaml_leaves_at_its_default_is_set_without_a_plus(
    tmp_path: Path,
) -> None:
    """The robot section is the backend's: any of its keys composes as `robot.<key>=...`,
    nested ones too, and a key the backend lacks is refused by name before the rig starts."""
    from jaxcur.robot.backends.sim_rig import sim_rig

    entry = load_entry_point()
    with initialize_config_dir(str(ROOT / "configs"), version_base=None):
        sim = entry.parse(compose("play", ["robot.placement_noise=0.002"]))
        katana = entry.parse(
            compose(
                "play",
                ["robot=katana", "robot.calibration=c.json", "robot.katana.library=/k/kni.so"],
            )
        )
        typo = entry.parse(compose("play", ["robot.placement_nois=0.002"]))
    assert sim.robot == {"kind": "sim", "placement_noise": 0.002}
    assert katana.robot["katana"]["library"] == "/k/kni.so"  # set over katana.yaml's keys,
    assert katana.robot["katana"]["base"]["z"] == 0.2015  # which stay
    with pytest.raises(ConfigError, match=re.escape("unknown config key 'robot.placement_nois'")):
        sim_rig(typo.robot, typo.play, tmp_path / "calibration.json")
    assert not (tmp_path / "calibration.json").exists()


def test_a_damaged_finished_run_is_not_extended(tmp_path: Path) -> None:
    player = play(tmp_path, 1)
    player.writer.finish()
    (tmp_path / "calibration.json").write_text("{}")
    before = snapshot(tmp_path)
    with pytest.raises(store.CorruptRunError, match=r"calibration\.json"):
        started(PlayConfig(interactions=2, seed=1), tmp_path, resume=True)
    assert snapshot(tmp_path) == before


KILLED_RUN = ["interactions=2", "frames=[0,1]", "video=true", "progress=false"]


def clean_run(run_dir: Path, interactions: int, frames: list[int], segment: int = 1) -> None:
    """Asserts what a run resumed to its end after a kill must be: it verifies, holds no
    temporary file and nothing outside its manifest, each chosen interaction's two frames
    once, `interactions` log rows of steps 0..n-1 and the checkpoint of all of them, and
    video segments (closed every `segment` interactions, the entry point's SEGMENT) that
    hold each interaction once, which play.mp4 joins (a kill loses the open segment)."""
    from jaxcur.robot import checkpoint, log
    from jaxcur.robot.reporting.video import read_video
    from jaxcur.robot.rundir import frame_name, segment_name

    done = store.verify(run_dir)
    on_disk = set(snapshot(run_dir))
    assert on_disk == set(done["files"]) | {store.DONE}, on_disk ^ set(done["files"])
    assert not [name for name in on_disk if store.TEMPORARY.match(Path(name).name)]
    shown = sorted(name for name in done["files"] if name.startswith("frames/"))
    assert shown == sorted(frame_name(step, i) for step in frames for i in (0, 1))
    rows = log.read_records(run_dir)
    assert [row.step for row in rows] == list(range(interactions))
    saved = checkpoint.load(run_dir / CHECKPOINT_NAME, learner_template())
    assert saved.step == len(rows) and saved.log == log.digest(rows)
    segments = sorted(name for name in done["files"] if name.startswith("video/"))
    starts = [int(Path(name).stem) for name in segments]
    assert segments == [segment_name(start) for start in starts]
    shot = 0
    for name, start, after in zip(segments, starts, [*starts[1:], interactions], strict=True):
        held = min(after, (start // segment + 1) * segment) - start  # its interactions
        assert sum(1 for _ in read_video(run_dir / name)) == 2 * held, name  # plan, outcome
        shot += 2 * held
    assert sum(1 for _ in read_video(run_dir / "play.mp4")) == shot


def learner_template():
    """A fresh learner: the template `checkpoint.load` reads a checkpoint into."""
    from jaxcur.core.agent import make_agent
    from jaxcur.core.params import AgentConfig, agent_params

    params = agent_params(AgentConfig(), "float32")
    return make_agent(3, AgentConfig(), "curiosity", "float32").init(params)


def kill_points(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[Path, list]:
    """Plays KILLED_RUN to its end in `tmp_path / "whole"`, copying the directory before each
    rename that commits a file there (`os.replace`: every write of the store, the log, the
    checkpoint, the frames, the video segments and the report ends with one): each copy is
    what a kill at that point leaves. Returns the run and [(copy, the file it commits)].
    The kill points start once RUN.json exists (before it, `store.begin`'s own first write).
    """
    entry = load_entry_point()
    monkeypatch.setattr(entry, "SEGMENT", 1)  # a segment closes after every interaction
    whole, kills = tmp_path / "whole", []
    replace = os.replace

    def copy_then_replace(source: str, target: str) -> None:
        if Path(target).is_relative_to(whole) and (whole / store.RUNNING).exists():
            kills.append((tmp_path / f"kill{len(kills):03d}", Path(target).relative_to(whole)))
            shutil.copytree(whole, kills[-1][0])
        replace(source, target)

    monkeypatch.setattr(os, "replace", copy_then_replace)
    play_app(whole)
    monkeypatch.setattr(os, "replace", replace)
    clean_run(whole, 2, [0, 1])
    return whole, kills


def play_app(run_dir: Path, *overrides: str) -> None:
    """The entry point's `play` on KILLED_RUN with `overrides` (a single run)."""
    entry = load_entry_point()
    with initialize_config_dir(str(ROOT / "configs"), version_base=None):
        cfg = compose("play", [*KILLED_RUN, *overrides])
    entry.play(cfg, entry.parse(cfg), run_dir)


def resume_each(whole: Path, kills: list[tuple[Path, Path]]) -> None:
    """Resumes each killed copy to its end, as a user would (resume=true where there is a
    checkpoint; else the refusal says resume=false), and checks it is `clean_run` with the
    uninterrupted run's log."""
    expected = read_log(whole).drop(columns=VOLATILE)
    for killed, _ in kills:
        play_app(killed, f"resume={str((killed / CHECKPOINT_NAME).exists()).lower()}")
        clean_run(killed, 2, [0, 1])
        pd.testing.assert_frame_equal(read_log(killed).drop(columns=VOLATILE), expected)


@pytest.fixture
def single_run(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(launch, "in_multirun", lambda: False)
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))


def test_a_kill_anywhere_in_an_interaction_resumes_to_a_clean_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, single_run: None
) -> None:
    """Every prefix of the second interaction's writes (its frames and their manifest
    entries, the log, the checkpoint, its video segment); the figures are drawn as stand-in
    files (drawing them takes seconds; they are written like any output). The whole run's
    kill points, the figures drawn, and a real SIGKILL are the slow cases."""
    from jaxcur.io.files import write_atomic
    from jaxcur.robot.reporting import report

    def placeholder(figure, path: Path) -> None:
        report.plt.close(figure)
        write_atomic(path, lambda tmp: tmp.write_bytes(b"figure"))

    monkeypatch.setattr(report.plots, "save_png", placeholder)
    whole, kills = kill_points(tmp_path, monkeypatch)
    names = [name.as_posix() for _, name in kills]
    second = kills[names.index("video/00000.mp4") + 1 : names.index("video/00001.mp4") + 1]
    committed = {name.as_posix() for _, name in second}
    assert {"frames/0001_0.png", LOG_NAME, CHECKPOINT_NAME, store.RUNNING} <= committed
    resume_each(whole, second)


@pytest.mark.slow
def test_a_kill_anywhere_in_a_run_resumes_to_a_clean_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, single_run: None
) -> None:
    whole, kills = kill_points(tmp_path, monkeypatch)
    assert len(kills) > 30 and str(kills[-1][1]) == store.DONE  # the report's too
    resume_each(whole, kills)


@pytest.mark.slow
def test_a_run_killed_at_a_random_time_resumes_to_a_clean_run(tmp_path: Path) -> None:
    """The in-process kill points, once by a real SIGKILL after a random delay into play,
    and the resume in a fresh process, as after a crash."""
    import random
    import signal
    import subprocess
    import time

    from .test_play import play_process

    args = ["interactions=4", "frames=[0,1,2,3]", "progress=false", f"hydra.run.dir={tmp_path}"]
    run = play_process(*args, wait=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and run.poll() is None and not (tmp_path / LOG_NAME).exists():
        time.sleep(0.05)
    delay = random.uniform(0.0, 2.0)  # about two interactions
    time.sleep(delay)
    run.send_signal(signal.SIGKILL)
    run.wait()
    killed = f"killed {delay:.2f} s after the first log row"
    print(killed)  # shown with a failure
    resume = (tmp_path / CHECKPOINT_NAME).exists()
    resumed = play_process(*args, f"resume={str(resume).lower()}", capture_output=True, timeout=600)
    assert resumed.returncode == 0, (killed, resumed.stderr[-2000:])
    clean_run(tmp_path, 4, [0, 1, 2, 3], segment=10)
