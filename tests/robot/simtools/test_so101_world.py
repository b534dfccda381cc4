"""Hardware in the loop with no hardware (`simtools.so101_world`): the real SO-101 rig
(`robot=so101`: `SO101Arm` -> pyserial -> pty -> `FakeFeetechBus` -> `MujocoServos` -> the
stand-in's MuJoCo SO-101, and `SnapshotCamera` -> HTTP -> its overhead camera) plays the
loop as jaxcur-play plays it, unchanged; each bus failure mid-play stops it cleanly.
"""

from __future__ import annotations

import math
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

import jaxcur
from jaxcur.robot.backends.feetech import GOAL_POSITION, Instruction, ServoError
from jaxcur.robot.backends.feetech_calibration import (
    load_calibration,
    percent_to_ticks,
    radians_to_ticks,
)
from jaxcur.robot.backends.opencv_camera import CameraConfig, SnapshotCamera
from jaxcur.robot.backends.so101 import BASE, SO101Arm, table_to_arm
from jaxcur.robot.geometry import BLOCK_SIZE
from jaxcur.robot.kinematics import so101
from jaxcur.robot.log import read_log
from jaxcur.robot.pipeline.calibration import Calibration
from jaxcur.robot.play import PlayConfig
from jaxcur.robot.rigs import recorded
from jaxcur.robot.rundir import open_player
from jaxcur.robot.seams import CameraError
from jaxcur.robot.simtools.so101_world import (
    PLAY_AREA,
    SO101World,
    rig_mount,
    sim_calibration,
)
from tests import entry
from tests.robot.backends.test_so101 import ROOT, shipped


def test_the_simulated_servos_calibration_holds_the_models_limits():
    """Every joint limit of the model is a tick inside its servo's calibrated range, angle
    0 at the range's middle; the file round-trips as lerobot-calibrate's."""
    cal = sim_calibration()
    for name, low, high in zip(so101.JOINTS, *so101.LIMITS, strict=True):
        motor = cal[name]
        assert motor.middle == 2048
        for angle in (low, high):
            assert motor.range_min < radians_to_ticks(angle, motor) < motor.range_max
    assert [m.id for m in cal.values()] == [1, 2, 3, 4, 5, 6]
    assert percent_to_ticks(0.0, cal["gripper"]) == cal["gripper"].range_min


def test_the_world_stands_the_arm_where_so101_yaml_has_it():
    """The stand-in's mount built from so101.yaml's base has its base frame there: its IK
    finds the SO-101 backend's own solution (`so101.inverse` through `table_to_arm`) at
    targets over the play area; and the play area is so101.yaml's."""
    config, play_area = shipped()
    assert play_area == PLAY_AREA and config.base == BASE
    mount = rig_mount(config.base, config.workspace, play_area)
    rng = np.random.default_rng(0)
    for _ in range(50):
        x, y = rng.uniform(-1, 1, 2) * play_area
        z, yaw = rng.uniform(0.0125, 0.12), rng.uniform(-math.pi, math.pi)
        backend = so101.inverse(*table_to_arm(x, y, z, yaw, config.base))
        found = mount.solutions(x, y, z, yaw)
        assert backend is not None and found
        assert min(np.abs(np.subtract(q, backend)).max() for q in found) < 1e-9


class Still:
    """A camera of one frame."""

    def __init__(self, frame: np.ndarray) -> None:
        self.frame = frame

    def snapshot(self) -> np.ndarray:
        return self.frame


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    with SO101World(tmp_path_factory.mktemp("so101_world")) as world:
        yield world


def test_the_world_writes_a_real_rigs_files_and_serves_its_camera(world):
    """follower.json is the servos' calibration (the bus holds it); calibration.json a
    camera calibration of the rendered board views; the snapshot URL gives the rendered
    frame, bit for bit (PNG), through the camera a config names; other paths are 404s."""
    robot = world.robot()
    assert load_calibration(robot["so101"]["calibration"]) == world.calibration
    assert Calibration.from_json(robot["calibration"]).rms_mm < 1.0
    camera = CameraConfig(**robot["camera"]).open()
    assert isinstance(camera, SnapshotCamera)
    frame = camera.snapshot()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    assert np.abs(frame.astype(int) - world.snapshot()).mean() < 1  # the arm sags meanwhile
    noise = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    rendered, world._camera = world._camera, Still(noise)
    try:
        assert np.array_equal(camera.snapshot(), noise)  # what was rendered, bit for bit
    finally:
        world._camera = rendered
    with pytest.raises(CameraError, match=r"snapshot.pngx.*no snapshot .*404"):
        SnapshotCamera(world.snapshot_url + "x")


def test_the_world_starts_with_the_blocks_spaced_on_its_play_area(world):
    ax, ay = PLAY_AREA
    for pose in world.sim.block_poses().values():
        x, y, z = pose.position
        assert abs(x) < ax and abs(y) < ay and z == pytest.approx(BLOCK_SIZE / 2, abs=1e-3)


def test_a_snapshot_camera_names_a_url_that_does_not_answer():
    with pytest.raises(CameraError, match=r"'http://127.0.0.1:9/snapshot.png': no snapshot"):
        SnapshotCamera("http://127.0.0.1:9/snapshot.png", timeout=1.0)
    with pytest.raises(ValueError, match=r"url='/dev/video0': expected an http"):
        SnapshotCamera("/dev/video0")


def test_the_person_at_the_rig_lays_a_thrown_block_flat_before_a_frame(tmp_path):
    """A block out of the play area by more than `stray` is laid flat inside it before the
    next snapshot, while the gripper is open, and the intervention is the world's."""
    with SO101World(tmp_path) as world:
        world._on_world(lambda: world.sim.set_block("red", 0.0, 0.095, BLOCK_SIZE / 2))
        world.snapshot()
        (event,) = world.interventions
        assert event["block"] == "red" and event["why"] == "out of the play area"
        x, y, _ = world.sim.block_pose("red").position
        assert abs(x) <= PLAY_AREA[0] and abs(y) <= PLAY_AREA[1]


def play(world, run_dir, *args):
    """jaxcur-play robot=so101 on the world, in this process (`tests.entry`)."""
    return entry.run(
        "play",
        "robot=so101",
        *world.overrides(),
        "video=false",
        "progress=false",
        f"hydra.run.dir={run_dir}",
        *args,
        cwd=ROOT,
    )


def goal_writes(world) -> int:
    return sum(
        p.code == Instruction.SYNC_WRITE and p.params[0] == GOAL_POSITION.address
        for p in world.bus.received()
    )


@pytest.mark.slow
def test_the_so101_backend_plays_20_interactions_through_the_fake_bus(tmp_path):
    """The whole loop on the real rig (`rigs.make_rig`, `robot=so101`), its moves and
    grasps through the pty bus against physics, the person at the rig its teacher (as a
    person answers a real rig's loop): 20 interactions logged, the run finished and
    verified with its calibration recorded, blocks stacked by the arm itself."""
    with SO101World(tmp_path / "world") as world:
        robot = world.robot()
        config = PlayConfig(interactions=20, seed=0, play_area=PLAY_AREA)

        run_dir = tmp_path / "run"
        player = open_player(
            run_dir, config, recorded(robot), False, lambda c: world.rig(config, c)
        )
        try:
            player.run()
            player.writer.finish(interactions_done=20)
        finally:
            player.rig.arm.close()
            player.writer.close()
        assert isinstance(player.rig.arm, SO101Arm)
        log = read_log(run_dir)
        assert list(log["step"]) == list(range(20))
        assert jaxcur.finished_runs(tmp_path)[0] == [run_dir]
        assert (run_dir / "calibration.json").read_text() == Path(robot["calibration"]).read_text()
        assert goal_writes(world) > 20 * 10  # waypoints of every move went over the bus
        assert (log["state"] > 0).any() and log["stable"].any()


def later(packets: int, world, inject) -> threading.Thread:
    """Calls `inject` once the bus has received `packets` more packets (mid-move, as the
    arm streams its polls)."""
    start = len(world.bus.received())

    def wait() -> None:
        while len(world.bus.received()) < start + packets:
            time.sleep(0.005)
        inject()

    thread = threading.Thread(target=wait, daemon=True)
    thread.start()
    return thread


FAILURES = {  # what the bus does -> what the stopped run says
    "silence": (lambda bus: bus.silence(3), "servo 3 did not answer"),
    "corrupt": (lambda bus: bus.corrupt(3), "from servo 3 has checksum"),
    "fault": (lambda bus: bus.fault(2, ServoError.OVERLOAD), "servo 2 reports a fault: overload"),
    "close": (lambda bus: bus.close(), "is gone"),
}


@pytest.mark.slow
@pytest.mark.parametrize("failure", list(FAILURES))
def test_a_bus_failure_mid_play_stops_the_run_cleanly(tmp_path, failure):
    """Injected mid-move in the second interaction: the run stops (exit code 3) naming the
    failure, with the first interaction logged and the run unfinished; once the bus is
    well again the run resumes to its end (a vanished port is a new port: that run stays
    stopped)."""
    inject, said = FAILURES[failure]
    with SO101World(tmp_path / "world") as world:
        run_dir = tmp_path / "run"
        assert play(world, run_dir, "interactions=1").returncode == 0
        thread = later(400, world, lambda: inject(world.bus))
        done = play(world, run_dir, "interactions=3", "resume=true")
        thread.join()
        assert done.returncode == 3, done.stderr
        assert "stopped: interaction 1: the arm failed" in done.stderr and said in done.stderr
        assert len(read_log(run_dir)) == 1
        assert jaxcur.finished_runs(tmp_path)[0] == []
        if failure == "close":
            return
        world.bus.silence(3, 0)
        world.bus.corrupt(3, 0)
        world.bus.fault(2, ServoError(0))
        done = play(world, run_dir, "interactions=3", "resume=true")
        assert done.returncode == 0, done.stderr
        assert list(read_log(run_dir)["step"]) == [0, 1, 2]


def test_fake_so101_physics_rejects_options_it_does_not_take(tmp_path, capsys):
    from jaxcur.apps import fake_so101

    with pytest.raises(SystemExit) as raised:
        fake_so101.parse_args(["--physics", str(tmp_path), "--speed", "100"])
    assert raised.value.code == 2
    assert "--speed is not allowed with --physics" in capsys.readouterr().err
    (tmp_path / "file").write_text("")
    with pytest.raises(SystemExit):
        fake_so101.parse_args(["--physics", str(tmp_path / "file")])
    assert "expected a directory" in capsys.readouterr().err


@pytest.mark.slow
def test_jaxcur_play_drives_jaxcur_fake_so101_physics_from_the_command_line(tmp_path):
    """Two processes as a user runs them: `jaxcur-fake-so101 --physics DIR` prints its port
    and the jaxcur-play command, which plays on it (here 2 interactions, in this process)."""
    import os
    import shlex
    import subprocess
    import sys

    fake = subprocess.Popen(
        [sys.executable, "-m", "jaxcur.apps.fake_so101", "--physics", str(tmp_path / "rig")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    try:
        port = fake.stdout.readline().strip()
        command = shlex.split(fake.stdout.readline())
        assert port.startswith("/dev/pts/")
        assert command[:2] == ["jaxcur-play", "robot=so101"]
        assert f"robot.so101.port={port}" in command
        url = next(a.split("=", 1)[1] for a in command if a.startswith("robot.camera.source="))
        with urllib.request.urlopen(url, timeout=10) as answer:
            assert answer.headers["Content-Type"] == "image/png"
        done = entry.run(
            "play",
            *command[1:],
            "interactions=2",
            "video=false",
            f"hydra.run.dir={tmp_path / 'run'}",
            cwd=ROOT,
        )
        assert done.returncode == 0, done.stderr
        assert len(read_log(tmp_path / "run")) == 2
    finally:
        fake.send_signal(2)
        _, err = fake.communicate(timeout=30)
    assert fake.returncode == 130, err
    assert "interrupted (Ctrl-C): the simulated SO-101, its bus and its camera are closed" in err
