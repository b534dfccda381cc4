"""A simulated SO-101 rig for the real backend: hardware in the loop with no hardware.

`SO101World(directory)` stands the stand-in's MuJoCo SO-101 (`backends.sim`, arm "so101")
where configs/robot/so101.yaml has the real one: its base on the 7 cm riser
(`so101.BASE`), its workspace and play area. Behind it are six fake STS3215 servos on a
pseudo-terminal (`fake_feetech.FakeFeetechBus` over `mujoco_servos.MujocoServos`), and its
overhead camera answers at an HTTP snapshot URL (`snapshot_url`, on 127.0.0.1). Into
`directory` it writes what a user of a real arm has from setting it up:

- `follower.json`: the servos' calibration, as `lerobot-calibrate` writes it
  (`sim_calibration`: each joint's range holds the model's limits, angle 0 in its middle;
  the gripper's 80 %, `SO101Config.gripper_open`, opens the fingers `Mount.open_gap`);
- `calibration.json`: the camera's table calibration, from rendered board views
  (`sim.calibrate_sim`), as docs/robot.md has a user calibrate.

`robot()` is the config's `robot` section that points the real rig (`robot=so101`,
`backends.so101_rig`) at it, and `overrides()` the same as jaxcur-play's command-line
overrides: the real backend then plays the whole loop against physics, unchanged, its moves
through the bus, its frames through `opencv_camera.SnapshotCamera`.

The world's side. The physics runs in wall-clock time (`MujocoServos`). Before each
snapshot, while the gripper is open (nothing in hand), the simulated person at the rig lays
a block left on an edge, out of the play area by more than `stray` metres, or out of the
workspace, flat on free floor nearby (`sim_rig.tidy`, with no `build_margin`: so101.yaml's
play area comes within 1 cm of its workspace's edge), as the paper's teacher did. These
are in `interventions`, not in the run's log, as a person's are not. The play loop's own
teacher calls (a stray top block, a jam) go as on any real rig: without a hand the loop
stops and asks, or a jam falls through; in-process, `hand` is that person's hand for the
loop's teacher.

Threads. MuJoCo's renderer works only on the thread whose GL context it made, so the
scene is built and rendered on one worker thread of the world's own; the bus's serving
thread steps the physics, and every render holds `MujocoServos.held`, so no frame is drawn
mid-step.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import http.server
import math
import threading
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

import cv2
import numpy as np

from jaxcur.robot.backends.feetech_calibration import (
    RESOLUTION,
    SO101_FOLLOWER_MOTORS,
    TICKS_PER_TURN,
    MotorCalibration,
    save_calibration,
)
from jaxcur.robot.backends.sim import Sim, SimCamera, SimConfig, calibrate_sim
from jaxcur.robot.backends.sim_arms import SO101Mount
from jaxcur.robot.backends.sim_rig import tidy
from jaxcur.robot.backends.so101 import BASE, WORKSPACE, SO101Config
from jaxcur.robot.geometry import BLOCK_SIZE, BasePose
from jaxcur.robot.kinematics import so101
from jaxcur.robot.play import PlayConfig, Rig
from jaxcur.robot.rigs import make_rig
from jaxcur.robot.seams import Workspace
from jaxcur.robot.simtools.fake_feetech import FakeFeetechBus
from jaxcur.robot.simtools.mujoco_servos import MujocoServos

__all__ = ["PLAY_AREA", "SO101World", "rig_mount", "sim_calibration"]

PLAY_AREA = (0.08, 0.05)  # configs/robot/so101.yaml's `play_area`: 1 cm inside its box
SERVO_FILE = "follower.json"
CAMERA_FILE = "calibration.json"
MIDDLE = RESOLUTION // 2  # the tick of angle 0 in every joint's range
GRIPPER_RANGE = (2048, 3400)  # ticks: the gripper's calibrated range, closed to open
T = TypeVar("T")


def sim_calibration() -> dict[str, MotorCalibration]:
    """The simulated servos' calibration: ids 1-6 in LeRobot's order, no homing offset,
    each joint's range centred on `MIDDLE` and wide enough for the model's limits
    (`so101.LIMITS`, one tick to spare), the gripper's `GRIPPER_RANGE`."""
    motors = {}
    for k, (name, servo_id) in enumerate(SO101_FOLLOWER_MOTORS.items()):
        if k < len(so101.JOINTS):
            widest = max(abs(so101.LIMITS.lower[k]), abs(so101.LIMITS.upper[k]))
            half = math.ceil(widest * TICKS_PER_TURN / (2 * math.pi)) + 1
            low, high = MIDDLE - half, MIDDLE + half
        else:
            low, high = GRIPPER_RANGE
        motors[name] = MotorCalibration(servo_id, 0, 0, low, high)
    return motors


def rig_mount(
    base: BasePose = BASE,
    workspace: Workspace = WORKSPACE,
    play_area: tuple[float, float] = PLAY_AREA,
) -> SO101Mount:
    """The stand-in's SO-101 with its base frame at `base` (table m; `base.z` the riser's
    height), reaching `workspace`, placing on `play_area`: a real rig's pose
    (`SO101Config.base`) as the stand-in mounts an arm."""
    c, s = math.cos(base.yaw), math.sin(base.yaw)
    px, py = so101.PAN_AXIS
    pan = (base.x + c * px - s * py, base.y + s * px + c * py)
    return SO101Mount(
        pan_axis=pan,
        heading=base.yaw,
        riser=base.z,
        play_area=play_area,
        workspace=workspace,
    )


class SO101World:
    """The simulated rig: a MuJoCo SO-101 behind a fake bus (`port`) and a snapshot camera
    (`snapshot_url`), with its calibration files in `directory`. Serves from construction
    until `close()` (or the end of a `with` block).

    `timestep` is the physics' (s); `stray` (m) how far out of the play area a block may lie
    before the person at the rig puts it back; `seed` the camera's noise stream (none by
    default: `SimConfig.image_noise` is 0).
    """

    def __init__(
        self,
        directory: str | Path,
        *,
        base: BasePose = BASE,
        workspace: Workspace = WORKSPACE,
        play_area: tuple[float, float] = PLAY_AREA,
        timestep: float = 0.001,
        stray: float = 0.02,
        seed: int = 0,
    ) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.base, self.play_area, self.stray = base, play_area, stray
        self.mount = rig_mount(base, workspace, play_area)
        self.interventions: list[dict] = []
        self._worker = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="so101-world")
        config = SimConfig(arm="so101", workspace=workspace, timestep=timestep)
        self.sim = self._on_world(lambda: Sim(config, mount=self.mount))
        self._on_world(self._lay_out)
        self._camera = SimCamera(self.sim, seed=seed)
        self._on_world(lambda: calibrate_sim(self.sim).to_json(self.directory / CAMERA_FILE))
        self.calibration = sim_calibration()
        save_calibration(self.calibration, self.directory / SERVO_FILE)
        gripper_open = SO101Config.gripper_open / 100  # of the range: the rig's open fingers
        self.servos = MujocoServos(
            self.sim,
            self.calibration,
            open_gap=self.mount.open_gap / gripper_open,
            timestep=timestep,
        )
        self.bus = FakeFeetechBus(self.servos.servos, calibration=self.calibration)
        self.port = self.bus.port
        self._server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), self._handler())
        self.snapshot_url = f"http://127.0.0.1:{self._server.server_address[1]}/snapshot.png"
        self._serving = threading.Thread(
            target=self._server.serve_forever, name="so101-camera", daemon=True
        )
        self._serving.start()
        self._closed = False

    def _lay_out(self) -> None:
        """The paper's start (§IV-B: the blocks equally spaced, all on the floor), on this
        rig's play area: two rows at half its |y|, the columns at half-steps of its |x|."""
        ax, ay = self.play_area
        n = len(self.sim.colours)
        columns = math.ceil(n / 2)
        for i, colour in enumerate(self.sim.colours):
            column, row = divmod(i, 2)
            x = -ax + (2 * column + 1) * ax / columns
            self.sim.set_block(colour, x, (row - 0.5) * ay, BLOCK_SIZE / 2)
        self.sim.settle()

    # -- what a real rig's config names --

    def robot(self) -> dict[str, Any]:
        """The `robot` section of a config (configs/robot/so101.yaml's keys) for this rig."""
        b = self.base
        return {
            "kind": "so101",
            "calibration": str(self.directory / CAMERA_FILE),
            "camera": {"source": self.snapshot_url, "warmup": 0},
            "so101": {
                "port": self.port,
                "calibration": str(self.directory / SERVO_FILE),
                "base": {"x": b.x, "y": b.y, "z": b.z, "yaw": b.yaw},
                "workspace": {
                    "x": list(self.mount.workspace.x),
                    "y": list(self.mount.workspace.y),
                    "z": list(self.mount.workspace.z),
                },
            },
        }

    def overrides(self) -> list[str]:
        """jaxcur-play's overrides, after `robot=so101`, that point it at this rig (the base
        and workspace are so101.yaml's unless this world was given others)."""
        robot = self.robot()
        args = [
            f"robot.so101.port={self.port}",
            f"robot.so101.calibration={robot['so101']['calibration']}",
            f"robot.calibration={robot['calibration']}",
            f"robot.camera.source={self.snapshot_url}",
            "robot.camera.warmup=0",
        ]
        if self.base != BASE:
            b = self.base
            args.append(f"robot.so101.base={{x: {b.x!r}, y: {b.y!r}, z: {b.z!r}, yaw: {b.yaw!r}}}")
        if self.mount.workspace != WORKSPACE:
            w = self.mount.workspace
            args.append(f"robot.so101.workspace={{x: {list(w.x)}, y: {list(w.y)}, z: {list(w.z)}}}")
        if tuple(self.play_area) != PLAY_AREA:
            args.append(f"play_area={list(self.play_area)}")
        return args

    # -- the world's side --

    def snapshot(self) -> np.ndarray:
        """The overhead camera's frame now (RGB), after the person at the rig has tidied
        (while the gripper is open)."""
        return self._on_world(self._tidy_and_render)

    def rig(self, config: PlayConfig, calibration: str | Path) -> Rig:
        """The real rig on this world (`rigs.make_rig` of `robot()`: the SO-101 backend on
        the bus, its camera at the URL), the person at the rig its teacher (`hand`):
        `make_rig` for `rundir.open_player`, in-process."""
        return dataclasses.replace(make_rig(self.robot(), config, calibration), teacher=self.hand)

    def hand(self, colour: str, x: float, y: float) -> None:
        """The person at the rig as the play loop's teacher (`Rig.teacher`, a
        `teacher.Hand`): puts block `colour` flat on the floor at (x, y) and lets it
        settle. The real rig has no hand (the loop stops and asks); `rig` gives it this
        one in-process."""

        def put() -> None:
            with self.servos.held():
                self.sim.set_block(colour, x, y, BLOCK_SIZE / 2)
                self.sim.settle()

        self._on_world(put)

    def _tidy_and_render(self) -> np.ndarray:
        with self.servos.held():
            if float(self.sim.joint_targets()[-1]) > BLOCK_SIZE:  # open: nothing in hand
                self.interventions.extend(
                    tidy(self.sim, self.play_area, margin=self.stray, build_margin=0.0)
                )
            return self._camera.snapshot()

    def _on_world(self, work: Callable[[], T]) -> T:
        """Runs `work` on the world's thread (the renderer's) and returns its result."""
        return self._worker.submit(work).result()

    def _handler(self) -> type[http.server.BaseHTTPRequestHandler]:
        world = self

        class Snapshot(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                if self.path.split("?")[0] != "/snapshot.png":
                    self.send_error(404, "only /snapshot.png is served")
                    return
                try:
                    frame = world.snapshot()
                except Exception as error:  # the world is gone: the camera names it
                    self.send_error(503, f"no frame: {error}")
                    return
                ok, png = cv2.imencode(".png", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
                if not ok:
                    self.send_error(500, "the frame could not be encoded")
                    return
                self.send_response(200)
                self.send_header("Content-Type", "image/png")
                self.send_header("Content-Length", str(len(png)))
                self.end_headers()
                self.wfile.write(png.tobytes())

            def log_message(self, format: str, *args: Any) -> None:
                """Quiet: a snapshot a frame is no news."""

        return Snapshot

    # -- lifetime --

    def close(self) -> None:
        """Stops the camera and the bus (the port vanishes) and frees the renderer.
        Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._server.shutdown()
        self._server.server_close()
        self.bus.close()
        self._on_world(self.sim.close)
        self._worker.shutdown()

    def __enter__(self) -> SO101World:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.close()
