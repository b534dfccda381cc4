"""The robot side's house rules: only the sim backend imports MuJoCo, so the real arms'
paths (the play loop, the entry point, their configs and rigs) load without it."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SIM_BACKEND = Path("jaxcur/robot/backends/sim.py")


def test_only_the_sim_backend_imports_mujoco() -> None:
    pattern = re.compile(r"^\s*(import mujoco|from mujoco)\b", re.MULTILINE)
    importers = sorted(
        path.relative_to(ROOT)
        for path in (ROOT / "jaxcur").rglob("*.py")
        if pattern.search(path.read_text())
    )
    assert importers == [SIM_BACKEND]


# the subprocesses' shared lines: MuJoCo blocked from being imported at all, and a camera
# calibration and a recorded camera in the temporary directory
BLOCK_MUJOCO = """
    import sys

    class NoMuJoCo:
        def find_spec(self, name, path=None, target=None):
            if name == "mujoco" or name.startswith("mujoco."):
                raise ImportError(f"{name} is blocked in this test")
            return None

    sys.meta_path.insert(0, NoMuJoCo())
"""
CALIBRATION_AND_CAMERA = """
    root, tmp = sys.argv[1], sys.argv[2]
    scale = (0.001, 0.0009375)  # metres per pixel on the table and at 75 mm
    homographies = [[[s, 0, -320 * s], [0, -s, 240 * s], [0, 0, 1]] for s in scale]
    Calibration((0.0, 0.075), np.array(homographies)).to_json(f"{tmp}/calibration.json")
    with VideoWriter(f"{tmp}/camera.avi") as video:  # the camera's source: a recording
        for _ in range(3):
            video.append(np.full((480, 640, 3), 120, np.uint8))
"""


def run_without_mujoco(code: str, tmp_path: Path) -> subprocess.CompletedProcess:
    """`code` in a fresh interpreter, with the repository root and `tmp_path` as its argv."""
    return subprocess.run(
        [sys.executable, "-c", code, str(ROOT), str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )


KATANA_WITHOUT_MUJOCO = textwrap.dedent(
    BLOCK_MUJOCO
    + """
    try:
        import mujoco
    except ImportError:
        pass
    else:
        raise SystemExit("the blocker let mujoco through")

    import numpy as np
    from hydra import compose, initialize_config_dir

    import jaxcur.apps.play as app
    import jaxcur.robot.play
    from jaxcur.robot.pipeline.calibration import Calibration
    from jaxcur.robot.play import Player
    from jaxcur.robot.reporting.video import VideoWriter
    from jaxcur.robot.backends.katana_rig import katana_rig
    from jaxcur.robot.rigs import recorded
    from jaxcur.robot.backends.kni import DirectKNI
    from tests.robot.backends.test_katana import FakeKNI

"""
    + CALIBRATION_AND_CAMERA
    + """    overrides = [
        "robot=katana",
        f"robot.calibration={tmp}/calibration.json",
        f"+robot.camera.source={tmp}/camera.avi",
        "+robot.camera.warmup=0",
        "+robot.katana.ip_address=10.0.0.2",
        "interactions=5",
    ]
    with initialize_config_dir(f"{root}/jaxcur/configs", version_base=None):
        job = app.parse(compose("play", overrides))
    section = recorded(job.robot)
    assert section["katana"]["ip_address"] == "10.0.0.2", section
    assert section["katana"]["library"] == "libkni_wrapper.so", section
    rig = katana_rig(job.robot, kni=DirectKNI(FakeKNI()))
    assert rig.arm.config.ip_address == "10.0.0.2"
    assert rig.camera.snapshot().shape == (480, 640, 3)
    player = Player(job.play, rig, tmp)
    assert player.config.interactions == 5 and rig.physics_state().size == 0
    assert not any(name.split(".")[0] == "mujoco" for name in sys.modules)
    print("katana path ok")
    """
)


def test_the_katana_path_loads_and_builds_without_mujoco(tmp_path: Path) -> None:
    done = run_without_mujoco(KATANA_WITHOUT_MUJOCO, tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "katana path ok" in done.stdout


def test_the_blocker_would_catch_a_mujoco_import(tmp_path: Path) -> None:
    """The same subprocess fails when the sim backend is imported: the check can fail."""
    code = KATANA_WITHOUT_MUJOCO.replace(
        "import jaxcur.robot.play\n", "import jaxcur.robot.play\nimport jaxcur.robot.backends.sim\n"
    )
    done = run_without_mujoco(code, tmp_path)
    assert done.returncode != 0 and "mujoco is blocked" in done.stderr


SO101_WITHOUT_MUJOCO = textwrap.dedent(
    BLOCK_MUJOCO
    + """

    import numpy as np
    from hydra import compose, initialize_config_dir

    import jaxcur.apps.play as app
    from jaxcur.robot.backends.feetech_calibration import save_calibration
    from jaxcur.robot.backends.so101_rig import so101_rig
    from jaxcur.robot.pipeline.calibration import Calibration
    from jaxcur.robot.play import Player
    from jaxcur.robot.reporting.video import VideoWriter
    from jaxcur.robot.rigs import recorded
    from jaxcur.robot.simtools.fake_feetech import FakeFeetechBus, so101_servos
    from tests.robot.backends.test_so101 import calibration

"""
    + CALIBRATION_AND_CAMERA
    + """    cal = calibration()
    save_calibration(cal, f"{tmp}/follower.json")
    with FakeFeetechBus(so101_servos(cal, speed=20000.0), calibration=cal) as fake:
        overrides = [
            "robot=so101",
            f"robot.calibration={tmp}/calibration.json",
            f"+robot.camera.source={tmp}/camera.avi",
            "+robot.camera.warmup=0",
            f"robot.so101.port={fake.port}",
            f"robot.so101.calibration={tmp}/follower.json",
            "interactions=5",
        ]
        with initialize_config_dir(f"{root}/jaxcur/configs", version_base=None):
            job = app.parse(compose("play", overrides))
        assert job.play.play_area == (0.08, 0.05), job.play.play_area
        section = recorded(job.robot)
        assert section["so101"]["port"] == fake.port and section["camera"]["warmup"] == 0
        rig = so101_rig(job.robot)
        assert rig.arm.bus is not None and rig.arm.workspace.x == (-0.09, 0.09)
        assert rig.camera.snapshot().shape == (480, 640, 3)
        player = Player(job.play, rig, tmp)
        assert player.config.interactions == 5 and rig.physics_state().size == 0
        rig.arm.close()
    assert not any(name.split(".")[0] == "mujoco" for name in sys.modules)
    print("so101 path ok")
    """
)


def test_the_so101_path_loads_and_builds_without_mujoco(tmp_path: Path) -> None:
    """The SO-101's config, rig and play loop, on the fake bus (which imports no MuJoCo
    either), with MuJoCo blocked."""
    done = run_without_mujoco(SO101_WITHOUT_MUJOCO, tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "so101 path ok" in done.stdout
