"""The play loop on the stand-in: a short run, exact resume, faults, and the entry point."""

import dataclasses
import json
import os
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jaxcur.core.checks import ConfigError
from jaxcur.io.store import RunRefusedError
from jaxcur.robot.backends.sim_rig import sim_rig
from jaxcur.robot.checkpoint import CHECKPOINT_NAME
from jaxcur.robot.log import LOG_NAME, read_log
from jaxcur.robot.pipeline.choice import choose, rank_pairs
from jaxcur.robot.play import Notes, PlayConfig
from jaxcur.robot.rundir import open_player
from jaxcur.robot.simtools.faults import FaultConfig
from tests import entry

ROOT = Path(__file__).resolve().parents[2]
SIM = {"kind": "sim"}
VOLATILE = ["wall_s", "host_ms"]  # timings differ run to run; everything else must not


def jaxcur_play(*args, env=None):
    """jaxcur-play in this process (`tests.entry`); a Katana's KNI worker is still a process
    of its own, started by the backend, and inherits `env` with the rest of os.environ."""
    return entry.run("play", *args, env=env, cwd=ROOT)


def play_process(*args, wait=True, **kwargs):
    """jaxcur-play in a fresh process (`experiments/play.py`), for what needs a process: a
    run killed mid-interaction, and its resume in a process that starts anew. `wait`: run it
    to its end (subprocess.run), else start it and return the Popen."""
    start = subprocess.run if wait else subprocess.Popen
    command = [sys.executable, "experiments/play.py", *args]
    return start(command, cwd=ROOT, env={**os.environ, "MUJOCO_GL": "egl"}, **kwargs)


def started(config, run_dir, resume=False):
    """The started Player of a stand-in run in `run_dir` (as experiments/play.py opens it)."""
    return open_player(
        run_dir, config, SIM, resume, lambda calibration: sim_rig(SIM, config, calibration)
    )


def play(run_dir, interactions, resume=False, **kwargs):
    config = PlayConfig(interactions=interactions, seed=kwargs.pop("seed", 1), **kwargs)
    player = started(config, run_dir, resume)
    player.run()
    player.rig.sim.close()
    return player


def test_rank_pairs_puts_the_choice_first_then_q_order():
    q = np.zeros((4, 6))
    q[1, 2], q[0, 3] = 0.5, 0.9
    available = np.zeros((4, 6), dtype=bool)
    available[[0, 1]] = True
    ranked = rank_pairs(q, available, (1, 2), np.random.default_rng(0))
    assert ranked[:2] == [(1, 2), (0, 3)] and len(ranked) == 12 and len(set(ranked)) == 12


def test_a_short_run_logs_every_interaction(tmp_path):
    player = play(tmp_path, 4)
    log = pd.read_parquet(tmp_path / LOG_NAME)
    assert list(log["step"]) == [0, 1, 2, 3]
    assert set(log["state"]) <= {0, 1, 2} and log["action"].between(0, 5).all()
    assert log["prediction"].between(0, 1).all()
    assert {f"lp_h{h}_a{a}" for h in range(3) for a in range(6)} <= set(log.columns)
    assert sum(len(s) for s in player.model.stacks()) == 4


def test_memory_tracks_the_true_heights_during_play(tmp_path):
    config = PlayConfig(interactions=12, seed=1)
    player = started(config, tmp_path)
    rig = player.rig
    states = set()
    for _ in range(12):
        record = player.interact()
        truth = {c: round(p.position[2] / 0.025 + 0.5) for c, p in rig.sim.block_poses().items()}
        assert player.model.heights() == truth, player.step  # occluded blocks included
        # the inferred outcome is the physical one: the placed block ended one level up
        assert record.stable == (truth[record.picked] == record.state + 1), player.step
        states.add((record.state, record.stable))
    # placements on the floor, stacks that stood and ones that fell
    assert {(0, True), (1, True)} <= states and any(not stable for _, stable in states)
    rig.sim.close()


def test_resume_repeats_the_uninterrupted_run(tmp_path):
    whole = play(tmp_path / "whole", 6)
    play(tmp_path / "split", 3)
    resumed = play(tmp_path / "split", 6, resume=True)
    a = pd.read_parquet(tmp_path / "whole" / LOG_NAME).drop(columns=VOLATILE)
    b = pd.read_parquet(tmp_path / "split" / LOG_NAME).drop(columns=VOLATILE)
    pd.testing.assert_frame_equal(a, b)
    for x, y in zip(
        np.asarray(whole.agent_state.predictors.a_inv),
        np.asarray(resumed.agent_state.predictors.a_inv),
        strict=True,
    ):
        np.testing.assert_array_equal(x, y)
    assert whole.model == resumed.model


def test_a_crash_after_the_log_write_loses_only_that_interaction(tmp_path):
    play(tmp_path, 3)
    log = pd.read_parquet(tmp_path / LOG_NAME)
    # as if the process died after writing row 3 but before checkpointing it
    extra = log.iloc[[-1]].assign(step=3)
    pd.concat([log, extra]).to_parquet(tmp_path / LOG_NAME, index=False)
    player = play(tmp_path, 4, resume=True)
    assert [r.step for r in player.rows] == [0, 1, 2, 3]


def test_a_fresh_start_refuses_an_existing_run(tmp_path):
    play(tmp_path, 1)
    with pytest.raises(RunRefusedError, match="resume=true"):
        play(tmp_path, 2)
    assert (tmp_path / CHECKPOINT_NAME).exists()


FAULT_SEEN_AS = {  # an injected fault's kind -> the kind of fault the loop logs for it
    "grasp_slip": "grasp_slip",
    "camera_fail": "camera_fail",
    "perception_miss": "perception_miss",
    "block_knocked": "block_moved",
}


def handled_faults(log):
    """The kinds of fault injected in a play log (skipped ones left out), each checked to
    be seen, as `FAULT_SEEN_AS` says, and handled in the interaction it was injected in."""
    injected, detected = map(json.loads, log["injected"]), map(json.loads, log["faults"])
    kinds = set()
    for armed, seen in zip(injected, detected, strict=True):
        if armed is None or armed.get("skipped"):
            continue
        kinds.add(armed["kind"])
        assert any(f["kind"] == FAULT_SEEN_AS[armed["kind"]] for f in seen), (armed, seen)
        assert all("handling" in f for f in seen)
    return kinds


def test_injected_faults_are_all_logged_and_handled(tmp_path):
    play(tmp_path, 12, faults=FaultConfig(rate=0.5), seed=4)
    log = pd.read_parquet(tmp_path / LOG_NAME)
    assert len(log) == 12
    assert len(handled_faults(log)) >= 3


@pytest.mark.parametrize(
    ("key", "value"),
    [("interactions", 0), ("method", "greedy"), ("max_height", 4), ("seed", 2**32), ("seed", -1)],
)
def test_bad_play_config_names_the_key(key, value):
    with pytest.raises(ConfigError, match=key):
        PlayConfig(**{key: value})


def test_entry_point_writes_the_run_directory(tmp_path):
    done = jaxcur_play(
        "interactions=3", "frames=[0,2]", f"hydra.run.dir={tmp_path}", "progress=false"
    )
    assert done.returncode == 0, done.stderr[-3000:]
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    assert figures["interactions"] == 3 and figures["host_ms_median"] > 0
    # it says where it plays, counting interactions from 0 as the log and frames do, and
    # keeps the libraries' INFO lines (PyOpenGL, JAX's TPU probe) out of its log
    said = done.stdout + done.stderr
    assert f"playing interactions 0..2 of curiosity into {tmp_path}" in said
    assert "OpenGL" not in said and "tpu" not in said
    for name in ("fig6.png", "fig7.png", "play.mp4", "summary.json", LOG_NAME, "calibration.json"):
        assert (tmp_path / name).exists(), name
    assert len(list((tmp_path / "frames").glob("*.png"))) == 4  # plan + outcome, 2 steps
    bad = jaxcur_play("faults.rate=2", f"hydra.run.dir={tmp_path / 'bad'}")
    assert bad.returncode == 2 and "faults.rate" in bad.stderr
    assert not (tmp_path / "bad" / LOG_NAME).exists()


def test_the_teacher_lays_leaning_and_thrown_blocks_flat(tmp_path):
    from jaxcur.robot.backends.sim import Sim
    from jaxcur.robot.backends.sim_rig import tidy
    from jaxcur.robot.geometry import BLOCK_SIZE

    sim = Sim()
    try:
        sim.set_block("red", 0.0, 0.0, BLOCK_SIZE / 2)
        sim.data.qpos[sim._qpos_slice("red")][3:] = [0.924, 0.383, 0.0, 0.0]  # 45° about x
        sim.set_block("blue", 0.3, 0.0, BLOCK_SIZE / 2)  # far outside the play area
        sim.settle(0.2)
        events = tidy(sim, (0.14, 0.1))
        assert sorted(e["block"] for e in events) == ["blue", "red"]
        for colour in ("red", "blue"):
            pose = sim.block_pose(colour)
            assert pose.upright and abs(pose.position[0]) <= 0.14
        assert tidy(sim, (0.14, 0.1)) == []
    finally:
        sim.close()


@pytest.mark.slow
def test_a_killed_run_resumes_to_the_uninterrupted_log(tmp_path):
    """The run killed (SIGKILL) mid-interaction is a process, and so is its resume (a fresh
    process, as after a crash); the uninterrupted run it is compared with runs in this one."""
    import signal
    import time

    def args(where, *extra):
        return [
            "interactions=8",
            "video=false",
            "frames=[]",
            "progress=false",
            f"hydra.run.dir={where}",
            *extra,
        ]

    whole = jaxcur_play(*args(tmp_path / "whole"))
    assert whole.returncode == 0, whole.stderr[-2000:]
    run = play_process(
        *args(tmp_path / "killed"),
        wait=False,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    log = tmp_path / "killed" / LOG_NAME
    deadline = time.time() + 300
    while time.time() < deadline and run.poll() is None:
        if log.exists() and len(read_log(log.parent)) >= 3:
            break
        time.sleep(0.05)
    run.send_signal(signal.SIGKILL)  # mid-interaction, most likely
    run.wait()
    assert len(pd.read_parquet(log)) < 8
    resumed = play_process(
        *args(tmp_path / "killed", "resume=true"), capture_output=True, timeout=600
    )
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    a = pd.read_parquet(tmp_path / "whole" / LOG_NAME).drop(columns=VOLATILE)
    b = pd.read_parquet(log).drop(columns=VOLATILE)
    pd.testing.assert_frame_equal(a, b)
    with (
        np.load(tmp_path / "whole" / CHECKPOINT_NAME) as x,
        np.load(tmp_path / "killed" / CHECKPOINT_NAME) as y,
    ):
        assert x.files == y.files
        for key in x.files:  # the learner, the world model and the physics
            np.testing.assert_array_equal(x[key], y[key])


def test_katana_without_a_calibration_is_a_config_error(tmp_path):
    done = jaxcur_play("robot=katana", f"hydra.run.dir={tmp_path}")
    assert done.returncode == 2 and "robot.calibration" in done.stderr


def jamming(check_pick, jammed: set[str]):
    """The safety monitor's `check_pick` with the picks of the blocks in `jammed` (a set
    the caller may shrink) vetoed for clearance."""

    def jam(world, colour):
        verdict = check_pick(world, colour)
        if colour not in jammed:
            return verdict
        veto = {"kind": "veto_clearance", "move": "pick", "block": colour}
        return dataclasses.replace(
            verdict, allowed=False, interventions=(*verdict.interventions, veto)
        )

    return jam


def test_a_jammed_choice_has_the_teacher_free_a_block_for_it(tmp_path):
    """The agent's own pair has a placement but every block it could pick is vetoed: the
    choice falls through to the next pair, and the teacher frees one jammed block so the
    agent's pair goes ahead (not the loop of always taking the runner-up)."""
    config = PlayConfig(interactions=1, seed=0)
    player = started(config, tmp_path)
    rig = player.rig
    model, rng, ranked = player.model, np.random.default_rng(0), [(1, 5), (0, 0)]

    def chosen(world, interventions):
        scene = player._scene(world)
        return choose(world, ranked, scene, rig.calibration, player.safety, rng, interventions)

    first = chosen(model, []).choice
    base = first.target.below  # the block the agent's pair goes on, picking any other one
    jammed = set(model.tops()) - {base}
    teacher = player.teacher.hand
    jam = jamming(player.safety.check_pick, jammed)

    def freeing_teacher(colour, x, y):
        jammed.discard(colour)
        teacher(colour, x, y)

    player.safety.check_pick, player.teacher.hand = jam, freeing_teacher
    interventions = []
    found = chosen(model, interventions)
    assert found.choice.placement.rank == 1 and found.choice.picked == base  # the runner-up
    assert sorted(found.jammed) == sorted(set(model.tops()) - {base})
    assert player.teacher.clear_jam(player._scene(model), found.jammed, rng, interventions)
    (nudge,) = [i for i in interventions if i["kind"] == "teacher_nudge"]
    assert nudge["block"] in found.jammed and nudge["block"] not in jammed
    _, model = player._look(model, Notes())
    found = chosen(model, [])
    placement = found.choice.placement
    assert placement.rank == 0 and (placement.state, placement.action) == (1, 5)
    assert found.choice.picked not in jammed and found.jammed == ()  # the freed or old base
    rig.sim.close()


def test_the_teacher_frees_blocks_one_by_one_until_a_placement_passes(tmp_path):
    """Every pick vetoed, and the teacher's first move leaves its block jammed (a block put
    on free floor can still be too near another for an articulated arm's fingers): where
    play would stop, the teacher frees another, and the interaction goes ahead."""
    config = PlayConfig(interactions=1, seed=0)
    player = started(config, tmp_path)
    rig = player.rig
    jammed = set(player.model.tops())
    hand = player.teacher.hand
    jam = jamming(player.safety.check_pick, jammed)
    moves = []

    def slow_teacher(colour, x, y):  # its first move frees nothing
        moves.append(colour)
        if len(moves) > 1:
            jammed.discard(colour)
        hand(colour, x, y)

    player.safety.check_pick, player.teacher.hand = jam, slow_teacher
    record = player.interact()
    nudges = [i["block"] for i in record.interventions if i["kind"] == "teacher_nudge"]
    assert nudges == moves and len(moves) == 2
    assert record.picked == moves[-1] and record.picked not in jammed
    rig.sim.close()


def test_without_a_teacher_a_jammed_choice_falls_through(tmp_path):
    config = PlayConfig(interactions=1, seed=0)
    player = started(config, tmp_path)
    rig = player.rig
    player.teacher.hand = None
    scene = player._scene(player.model)
    assert not player.teacher.clear_jam(scene, ("red",), np.random.default_rng(0), [])
    rig.sim.close()


def test_the_loop_plays_a_signal_registered_outside_the_package(tmp_path):
    """tests/plugins/surprise.py registers "surprise"; play runs it like a built-in."""
    player = play(tmp_path, 3, method="surprise", plugins=("tests.plugins.surprise",))
    log = pd.read_parquet(tmp_path / LOG_NAME)
    assert list(log["step"]) == [0, 1, 2]
    table = np.asarray(player.agent_state.signal.table)  # the plug-in's observed table
    tried = set(zip(log["state"], log["action"], strict=True))
    untried = [(h, a) for h in range(3) for a in range(6) if (h, a) not in tried]
    assert all(table[h, a] == 1.0 for h, a in untried)  # its `first` value
    for row in log.itertuples():
        assert 0.0 <= table[row.state, row.action] <= 4.0  # (y - w.x)^2 of a try


def test_a_failed_arm_stops_the_loop_cleanly_with_its_state_saved(tmp_path):
    """An ArmError mid-interaction (a dead KNI worker, a move read back off target) is a
    clean stop: the interactions done are logged and checkpointed, and a resume goes on."""
    from jaxcur.robot import checkpoint
    from jaxcur.robot.play import PlayStoppedError
    from jaxcur.robot.seams import ArmError

    config = PlayConfig(interactions=4, seed=1)
    player = started(config, tmp_path)
    player.interact()
    player.interact()
    reach = player.rig.arm.reach

    def dead(*args):
        raise ArmError("the KNI worker exited with code 1 during moveToPos")

    player.rig.arm.reach = dead
    with pytest.raises(PlayStoppedError, match=r"interaction 2: the arm failed: the KNI worker"):
        player.run()
    player.rig.arm.reach = reach
    player.rig.sim.close()
    player.writer.close()  # the stopped process ends, and its lock with it
    assert len(read_log(tmp_path)) == 2
    assert checkpoint.load(tmp_path / CHECKPOINT_NAME, player._init(player.params)).step == 2
    resumed = play(tmp_path, 4, resume=True, seed=1)
    assert resumed.step == 4 and len(read_log(tmp_path)) == 4


def test_dry_run_and_power_off_are_for_a_real_arm():
    from jaxcur.apps.play import PlayJob

    with pytest.raises(ConfigError, match=r"dry_run=True.*robot=katana"):
        PlayJob(robot={"kind": "sim"}, dry_run=True)
    with pytest.raises(ConfigError, match=r"power_off=True.*robot=katana"):
        PlayJob(robot={"kind": "sim"}, power_off=True)


@pytest.mark.parametrize("mode", ["", "power_off", "refuse", "no_gripper"])
def test_the_katana_dry_run_connects_checks_and_parks(tmp_path, mode):
    """`robot=katana dry_run=true` on the stub library: no calibration file, no camera,
    no run directory written; a failing arm is exit code 2 with KNI's reason."""
    from omegaconf import OmegaConf

    from jaxcur.config import from_mapping
    from jaxcur.robot.backends.katana import KatanaConfig
    from tests.robot.backends import kni_stub

    stub = kni_stub.build(tmp_path)
    run = [
        "robot=katana",
        "dry_run=true",
        f"+robot.katana.library={stub}",
        f"hydra.run.dir={tmp_path}/run",
    ]
    if mode == "power_off":
        run.append("power_off=true")
    done = jaxcur_play(*run, env={"KNI_STUB_MODE": "" if mode == "power_off" else mode})
    if mode in ("", "power_off"):
        assert done.returncode == 0, done.stderr[-2000:]
        seen = json.loads(done.stdout.strip().splitlines()[-1])
        assert seen["dry_run"] == "ok"
        assert seen["motors"] == ("off" if mode else "on")
        raw = OmegaConf.to_container(OmegaConf.load(ROOT / "jaxcur/configs/robot/katana.yaml"))
        park = from_mapping(KatanaConfig, raw.get("katana"), "katana").park
        assert seen["parked"] == pytest.approx(park, abs=1e-4)  # read back at the park pose
        assert not (tmp_path / "run" / "interactions.parquet").exists()
    elif mode == "refuse":
        assert done.returncode == 2
        assert "dry run failed: the KNI worker exited with code 1 during initKatana" in done.stderr
    else:
        assert done.returncode == 2
        assert "did not move on closeGripper" in done.stderr


def test_a_katana_that_cannot_connect_stops_play_before_it_starts(tmp_path):
    """`initKatana` calling exit(1) (nothing at the address) ends the KNI worker, not the
    loop: the entry point stops with exit code 2 and KNI's reason, having played nothing."""
    from jaxcur.robot.pipeline.calibration import Calibration
    from jaxcur.robot.reporting.video import VideoWriter
    from tests.robot.backends import kni_stub

    scale = (0.001, 0.0009375)  # metres per pixel on the table and at 75 mm
    homographies = [[[s, 0, -320 * s], [0, -s, 240 * s], [0, 0, 1]] for s in scale]
    Calibration((0.0, 0.075), np.array(homographies)).to_json(tmp_path / "calibration.json")
    with VideoWriter(tmp_path / "camera.avi") as video:
        video.append(np.full((480, 640, 3), 120, np.uint8))
    done = jaxcur_play(
        "robot=katana",
        f"robot.calibration={tmp_path}/calibration.json",
        f"+robot.camera.source={tmp_path}/camera.avi",
        "+robot.camera.warmup=0",
        f"robot.katana.library={kni_stub.build(tmp_path)}",
        f"hydra.run.dir={tmp_path}/run",
        env={"KNI_STUB_MODE": "refuse"},
    )
    assert done.returncode == 2, done.stderr[-2000:]
    assert "the arm failed: the KNI worker exited with code 1 during initKatana" in done.stderr
    assert not (tmp_path / "run" / LOG_NAME).exists()


def test_the_floor_fallback_tries_free_floor_farther_out(tmp_path):
    """Where the free point `search` offers is vetoed for clearance (seed 1 met this at
    interaction 48: the point lay beside a three-block tower), `choose_floor` tries free
    floor farther from the centre; `choose` itself is unchanged and still finds nothing."""
    from jaxcur.robot.pipeline.choice import choose_floor
    from jaxcur.robot.pipeline.safety import Verdict

    config = PlayConfig(interactions=1, seed=0)
    player = started(config, tmp_path)
    rig, model = player.rig, player.model
    scene = player._scene(model)
    first = rig.calibration.pixel_to_table(np.asarray(scene.free_point(), dtype=float), 0.0)
    check_place = player.safety.check_place

    def crowded(world, x, y, s, colour):  # vetoed within 3 cm of the first free point
        verdict = check_place(world, x, y, s, colour)
        if np.hypot(x - first[0], y - first[1]) >= 0.03:
            return verdict
        veto = {"kind": "veto_clearance", "move": "place", "obstacles": ["test"]}
        return dataclasses.replace(verdict, allowed=False, interventions=(veto,))

    player.safety.check_place = crowded
    rng, ranked = np.random.default_rng(0), [(0, 0)]
    args = (model, ranked, scene, rig.calibration, player.safety, rng)
    assert choose(*args, []).choice is None
    interventions = []
    choice = choose_floor(*args, interventions)
    assert choice is not None and choice.placement.state == 0 and choice.placement.rank == 0
    assert np.hypot(choice.target.x - first[0], choice.target.y - first[1]) >= 0.03
    assert isinstance(choice.place, Verdict) and choice.place.allowed
    assert any(i["kind"] == "veto_clearance" for i in interventions)  # the near ones, logged
    assert choose_floor(model, [(1, 5)], scene, rig.calibration, player.safety, rng, []) is None
    rig.sim.close()


def test_a_multirun_over_seeds_gives_each_seed_its_own_run(tmp_path, capsys):
    """`jaxcur-play -m seed=0,1` (a population, as Hydra's launchers run it): each job plays
    in its own subdirectory of the sweep, not in one shared `hydra.run.dir`; and
    experiments/robot_vs_world.py reads the population beside a robot_world run."""
    world = tmp_path / "world"
    made = entry.run(
        "fig5",
        "--config-name",
        "robot_world",
        "seeds=2",
        "steps=3",
        "methods=[curiosity]",
        "progress=false",
        f"hydra.run.dir={world}",
        cwd=ROOT,
    )
    assert made.returncode == 0, made.stderr[-3000:]
    tmp_path = tmp_path / "play"
    done = jaxcur_play(
        "-m",
        "seed=0,1",
        "interactions=2",
        "video=false",
        "progress=false",
        "frames=[]",
        f"hydra.sweep.dir={tmp_path}",
    )
    assert done.returncode == 0, done.stderr[-3000:]
    logs = [read_log(tmp_path / job) for job in ("0", "1")]
    assert [len(log) for log in logs] == [2, 2]
    for job in (0, 1):
        assert f"seed: {job}\n" in (tmp_path / str(job) / "config.yaml").read_text()
    both = pd.concat(logs)
    assert (both["chosen_state"] >= 0).all()
    admitted = both[[f"adm_h{h}_a{a}" for h in range(3) for a in range(6)]].to_numpy()
    assert set(np.unique(admitted)) <= {0.0, 1.0} and admitted.any(axis=1).all()
    script = str(ROOT / "experiments" / "robot_vs_world.py")
    argv = sys.argv
    sys.argv = [script, str(tmp_path), str(world), "--window", "2"]
    try:
        runpy.run_path(script, run_name="__main__")
    finally:
        sys.argv = argv
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0] == "2 finished robot runs; the abstract world's curiosity seeds"
    rows = [line.split(" | ") for line in lines[3:]]
    assert [row[0] for row in rows] == ["| 0-1"]  # the window of interactions 0 and 1
    robot_floor = float(rows[0][2])
    assert robot_floor == pytest.approx(float(np.mean(both["state"] == 0)), abs=0.005)
