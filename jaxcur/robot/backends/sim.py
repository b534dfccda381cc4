"""The MuJoCo stand-in for the paper's Katana set-up (paper §IV-B, SPEC §4).

A table, four 25 mm cubes of four colours, a fixed overhead camera (640×480) and an arm
(`SimConfig.arm`): by default the ideal gripper, a mocap body moved along straight lines
that holds a block through a weld equality switched on at grasp and off at release
(`SimArm`); or the MJCF of a Katana 6M180 or an SO-101 (`kinematics.mjcf`) mounted off the
play area (`sim_arms`), its position servos driven through `set_joint_targets` and `step`
(`sim_articulated.ArticulatedSimArm`, or a driver of its own), its fingers holding a block
by friction alone. Whether a placed block stays or falls is decided by the physics.

Solver settings (`SimConfig`; the MJCF text is `kinematics.mjcf.physics`, every scene's): a
1 ms step, the implicit-fast integrator, elliptic friction
cones with `impratio` 10 and stiff contacts (`solref` 4 ms, `solimp` 0.95–0.99). Under
them a cube released 1 mm above another, centred, comes to rest on it, and one released
15 mm off-centre (its centre of mass 2.5 mm beyond the edge) tips over and falls, every
time (`tests/robot/backends/test_sim.py`). Each block carries a visual-only plate on its top face,
so a segmentation render gives the visible top-face pixels of every block: ground truth
for tests. The play loop never reads the truth; it sees only `SimCamera.snapshot`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping, Sequence

import mujoco
import numpy as np

from jaxcur.core.checks import ConfigError, fail
from jaxcur.robot.backends.sim_arms import ARMS, MOUNTS, Mount
from jaxcur.robot.geometry import (
    BLOCK_SIZE,
    BOARD_POSITIONS,
    BOARD_SQUARE,
    BOARD_SQUARES,
    COLOURS,
    FINGER,
    FINGER_X,
    FINGER_Z,
    IMAGE_SHAPE,
    board_corners,
)
from jaxcur.robot.kinematics.mjcf import FINGER_JOINTS, GRASP_SITE, physics
from jaxcur.robot.pipeline.calibration import Calibration, calibrate
from jaxcur.robot.seams import DEFAULT_WORKSPACE, ArmError, Camera, CameraError, Workspace

_RGB = ((0.85, 0.12, 0.10), (0.10, 0.65, 0.20), (0.10, 0.25, 0.85), (0.95, 0.80, 0.10))
RGB: dict[str, tuple[float, float, float]] = dict(zip(COLOURS, _RGB, strict=True))  # by name
BOARD_HIDDEN = (0.0, 0.0, -1.0)  # below the table, out of view
BOARD_HEIGHTS = (0.0, 0.075)  # metres: on the table, and on a 75 mm riser (a 3-stack's top)
SIM_WORKSPACE = DEFAULT_WORKSPACE
WELD = 'solref="0.004 1" solimp="0.99 0.999 0.001"'  # a stiff weld: the block barely lags


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """The stand-in's scene, camera, noise and solver settings."""

    colours: Mapping[str, tuple[float, float, float]] = dataclasses.field(
        default_factory=lambda: dict(RGB)
    )
    camera_height: float = 1.2  # metres above the table, looking straight down
    fovy: float = 22.6  # degrees: about 1 px per mm on the table
    table_colour: tuple[float, float, float] = (0.62, 0.62, 0.60)
    placement_noise: float = 0.0015  # std of the gripper's xy error when placing, metres
    image_noise: float = 0.0  # std of Gaussian pixel noise, in grey levels (0..255)
    light_jitter: float = 0.0  # relative spread of light intensity, 0 = fixed lighting
    timestep: float = 0.001
    settle_time: float = 1.0  # seconds simulated after a release before the next frame
    speed: float = 0.25  # gripper speed, metres per second
    arm: str = "ideal"  # `sim_arms.ARMS`: the mocap gripper, or the Katana's or SO-101's model
    workspace: Workspace | None = None  # None: the arm's (`SIM_WORKSPACE` for the ideal one)

    def __post_init__(self) -> None:
        if self.arm not in ARMS:
            fail("sim.arm", self.arm, f"expected one of {list(ARMS)}")
        if self.workspace is None:
            mount = MOUNTS.get(self.arm)
            default = SIM_WORKSPACE if mount is None else mount.workspace
            object.__setattr__(self, "workspace", default)
        elif not isinstance(self.workspace, Workspace):
            fail("sim.workspace", self.workspace, "expected a Workspace (x, y, z ranges)")
        if len(self.colours) < 1:
            raise ConfigError("sim.colours={}: expected at least one block colour")
        for name, rgb in self.colours.items():
            if len(rgb) != 3 or not all(0.0 <= c <= 1.0 for c in rgb):
                raise ConfigError(f"sim.colours.{name}={rgb!r}: expected 3 values in [0, 1]")
        positive = {
            "camera_height": self.camera_height,
            "timestep": self.timestep,
            "settle_time": self.settle_time,
            "speed": self.speed,
        }
        for key, value in positive.items():
            if not value > 0:
                raise ConfigError(f"sim.{key}={value!r}: expected a number > 0")
        if not 0 < self.fovy < 120:
            raise ConfigError(f"sim.fovy={self.fovy!r}: expected degrees in (0, 120)")
        for key in ("placement_noise", "image_noise", "light_jitter"):
            if not getattr(self, key) >= 0:
                raise ConfigError(f"sim.{key}={getattr(self, key)!r}: expected a number >= 0")


def _rgba(rgb: Sequence[float]) -> str:
    return f"{rgb[0]} {rgb[1]} {rgb[2]} 1"


def scene_xml(config: SimConfig, mount: Mount | None = None) -> str:
    """The MJCF of the scene: table, blocks, gripper, checkerboard and camera; the arm
    `mount` if given, else `config.arm`'s (`MOUNTS`)."""
    half = BLOCK_SIZE / 2
    blocks = []
    for i, (name, rgb) in enumerate(config.colours.items()):
        x = -0.09 + 0.06 * i
        blocks.append(
            f'<body name="{name}" pos="{x} 0 {half}"><freejoint/>'
            f'<geom name="{name}" type="box" size="{half} {half} {half}" mass="0.01" '
            f'rgba="{_rgba(rgb)}" material="matte"/>'
            f'<geom name="{name}_top" type="box" size="{half} {half} 0.0001" '
            f'pos="0 0 {half + 0.0001}" contype="0" conaffinity="0" group="1" mass="0" '
            f'rgba="{_rgba(rgb)}" material="matte"/></body>'
        )
    nx, ny = BOARD_SQUARES
    squares = [
        f'<geom type="box" size="{BOARD_SQUARE / 2} {BOARD_SQUARE / 2} 0.0002" '
        f'pos="{(i - nx / 2 + 0.5) * BOARD_SQUARE} {(j - ny / 2 + 0.5) * BOARD_SQUARE} 0.0012" '
        f'rgba="0.05 0.05 0.05 1" material="matte" contype="0" conaffinity="0"/>'
        for i in range(nx)
        for j in range(ny)
        if (i + j) % 2 == 0
    ]
    board_half = (nx * BOARD_SQUARE / 2 + 0.02, ny * BOARD_SQUARE / 2 + 0.02)
    mount = _mount(config, mount)
    if mount is None:
        hand, sections = _ideal_gripper(config.colours)
    else:
        arm = mount.model()
        hand = mount.stand() + arm.body
        sections = (
            f"<tendon>{arm.tendon}</tendon><equality>{arm.equality}</equality>"
            f"<actuator>{arm.actuator}</actuator>"
        )
    return f"""
<mujoco model="jaxcur_blockworld">
  <compiler angle="radian"/>
  {physics(config.timestep)}
  <visual>
    <global offwidth="{IMAGE_SHAPE[1]}" offheight="{IMAGE_SHAPE[0]}"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0 0 0" specular="0 0 0"/>
    <quality shadowsize="0"/>
  </visual>
  <asset><material name="matte" specular="0" shininess="0" reflectance="0"/></asset>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 2" dir="0 0 -1" diffuse="0.75 0.75 0.75"
           specular="0 0 0" castshadow="false"/>
    <geom name="table" type="box" size="0.5 0.4 0.02" pos="0 0 -0.02"
          rgba="{_rgba(config.table_colour)}" material="matte"/>
    <camera name="overhead" pos="0 0 {config.camera_height}" xyaxes="1 0 0 0 1 0"
            fovy="{config.fovy}"/>
    {"".join(blocks)}
    {hand}
    <body name="board" mocap="true" pos="{" ".join(map(str, BOARD_HIDDEN))}">
      <geom type="box" size="{board_half[0]} {board_half[1]} 0.001" pos="0 0 0"
            rgba="0.95 0.95 0.95 1" material="matte" contype="0" conaffinity="0"/>
      {"".join(squares)}
    </body>
  </worldbody>
  {sections}
</mujoco>
"""


def _ideal_gripper(colours: Iterable[str]) -> tuple[str, str]:
    """The ideal gripper (a mocap body with two fingers) for `<worldbody>`, and its welds,
    one per block, switched on at grasp (`Sim.grasp`), for `<equality>`."""
    finger = f'type="box" size="{FINGER[0]} {FINGER[1]} {FINGER[2]}" rgba="0.3 0.3 0.32 1"'
    body = f"""<body name="gripper" mocap="true" pos="0 -0.35 0.3">
      <geom name="wrist" type="box" size="0.015 0.015 0.01" pos="0 0 0.035"
            rgba="0.3 0.3 0.32 1" material="matte" contype="0" conaffinity="0"/>
      <geom name="finger_l" pos="{-FINGER_X} 0 {FINGER_Z}" {finger} material="matte"/>
      <geom name="finger_r" pos="{FINGER_X} 0 {FINGER_Z}" {finger} material="matte"/>
    </body>"""
    welds = "".join(
        f'<weld name="hold_{name}" body1="gripper" body2="{name}" active="false" {WELD}/>'
        for name in colours
    )
    return body, f"<equality>{welds}</equality>"


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _quat_yaw(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@dataclasses.dataclass(frozen=True)
class BlockPose:
    """A block's ground-truth pose: centre in table metres, yaw about z, and tilt."""

    position: np.ndarray
    yaw: float
    upright: bool  # a face is up (the block is not resting on an edge)


def _mount(config: SimConfig, mount: Mount | None) -> Mount | None:
    """The scene's arm: `mount`, which must be an arm of `config.arm`'s kind, else that
    arm's `MOUNTS` entry (None: the ideal gripper)."""
    if mount is None:
        return MOUNTS.get(config.arm)
    if mount.name != config.arm:
        fail("sim.arm", config.arm, f"expected {mount.name!r}, the arm of the mount given")
    return mount


class Sim:
    """The physics world: owns the MuJoCo model and data; tests read its ground truth.

    `mount` stands the arm elsewhere than `MOUNTS` does (a rig of its own, as
    `simtools.so101_world` stands an SO-101 where configs/robot/so101.yaml has it); give
    `config.workspace` then too, as the default is `MOUNTS`'."""

    def __init__(self, config: SimConfig | None = None, mount: Mount | None = None) -> None:
        self.config = config or SimConfig()
        self.model = mujoco.MjModel.from_xml_string(scene_xml(self.config, mount))
        self.data = mujoco.MjData(self.model)
        self.colours = tuple(self.config.colours)
        self._block_ids = [self.model.body(n).id for n in self.colours]
        self._top_geoms = np.array([self.model.geom(f"{n}_top").id for n in self.colours])
        self.mount = _mount(self.config, mount)  # None: the ideal gripper
        if self.mount is None:
            self._welds = [self.model.equality(f"hold_{n}").id for n in self.colours]
            self._gripper_mocap = self.model.body("gripper").mocapid[0]
            self.servos: tuple[str, ...] = ()
        else:
            arm = self.mount.model()
            self.servos = arm.actuators
            self._servo_ids = np.array([self.model.actuator(n).id for n in self.servos])
            joints = [self.model.joint(n) for n in (*arm.joints, *FINGER_JOINTS)]
            self._qpos = np.array([j.qposadr[0] for j in joints])  # the arm's, then fingers'
            self._dofs = np.array([j.dofadr[0] for j in joints])
            self._site = self.model.site(GRASP_SITE).id
            self._pads = np.array([self.model.geom(f"{n}_pad").id for n in FINGER_JOINTS])
            self._pad_contacts = (
                self.model.geom_contype[self._pads].copy(),
                self.model.geom_conaffinity[self._pads].copy(),
            )
            self._park()
        self._board_mocap = self.model.body("board").mocapid[0]
        self._sun = self.model.light("sun").id
        self._sun_diffuse = self.model.light_diffuse[self._sun].copy()
        self._renderer = mujoco.Renderer(self.model, IMAGE_SHAPE[0], IMAGE_SHAPE[1])
        self.held: str | None = None
        mujoco.mj_forward(self.model, self.data)

    def close(self) -> None:
        """Frees the renderer's GL context."""
        self._renderer.close()

    @property
    def workspace(self) -> Workspace:
        """The arm's workspace box: `SimConfig.workspace`, the arm's own by default."""
        assert self.config.workspace is not None  # `SimConfig` fills in the arm's
        return self.config.workspace

    def get_state(self) -> np.ndarray:
        """The full physics state (MuJoCo's integration state), for a checkpoint."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return state

    def set_state(self, state: np.ndarray) -> None:
        """Puts the physics back into a state of `get_state`."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        mujoco.mj_setState(self.model, self.data, np.asarray(state, dtype=float), spec)
        mujoco.mj_forward(self.model, self.data)

    # ----- the scene ---------------------------------------------------------------------
    def _qpos_slice(self, colour: str) -> slice:
        joint = self.model.body(colour).jntadr[0]
        start = self.model.jnt_qposadr[joint]
        return slice(start, start + 7)

    def _qvel_slice(self, colour: str) -> slice:
        joint = self.model.body(colour).jntadr[0]
        start = self.model.jnt_dofadr[joint]
        return slice(start, start + 6)

    def set_block(self, colour: str, x: float, y: float, z: float, yaw: float = 0.0) -> None:
        """Puts a block's centre at (x, y, z) with the given yaw, at rest."""
        self.data.qpos[self._qpos_slice(colour)] = [x, y, z, *_yaw_quat(yaw)]
        self.data.qvel[self._qvel_slice(colour)] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def block_pose(self, colour: str) -> BlockPose:
        """Ground truth: where the block is now."""
        qpos = self.data.qpos[self._qpos_slice(colour)]
        rotation = np.empty(9)
        mujoco.mju_quat2Mat(rotation, qpos[3:])
        up = np.abs(rotation.reshape(3, 3)[2])  # |z-component| of each body axis
        return BlockPose(
            position=qpos[:3].copy(), yaw=_quat_yaw(qpos[3:]), upright=bool(up.max() > 0.99)
        )

    def block_poses(self) -> dict[str, BlockPose]:
        """Ground truth for every block."""
        return {c: self.block_pose(c) for c in self.colours}

    def show_board(self, x: float, y: float, z: float) -> None:
        """Puts the calibration checkerboard flat at (x, y, z); see `board_corners`."""
        self.data.mocap_pos[self._board_mocap] = [x, y, z]
        mujoco.mj_forward(self.model, self.data)

    def hide_board(self) -> None:
        """Moves the checkerboard out of the scene."""
        self.show_board(*BOARD_HIDDEN)

    def step(self, seconds: float) -> None:
        """Advances the physics by the given time."""
        mujoco.mj_step(self.model, self.data, nstep=max(1, round(seconds / self.config.timestep)))

    def settle(self, seconds: float | None = None) -> None:
        """Lets the blocks come to rest (the configured settle time by default)."""
        self.step(self.config.settle_time if seconds is None else seconds)

    def set_lighting(self, scale: float) -> None:
        """Scales the overhead light's intensity (1 = the default lighting)."""
        self.model.light_diffuse[self._sun] = np.clip(self._sun_diffuse * scale, 0.0, 1.0)

    # ----- rendering ---------------------------------------------------------------------
    def render(self) -> np.ndarray:
        """The overhead camera's clean RGB frame."""
        self._renderer.update_scene(self.data, camera="overhead")
        return self._renderer.render().copy()

    def segmentation(self) -> np.ndarray:
        """Ground truth: per pixel, the index of the block whose top face is seen, else -1."""
        self._renderer.enable_segmentation_rendering()
        try:
            self._renderer.update_scene(self.data, camera="overhead")
            seg = self._renderer.render()
        finally:
            self._renderer.disable_segmentation_rendering()
        geom = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
        lookup = np.full(self.model.ngeom + 1, -1)
        lookup[self._top_geoms] = np.arange(len(self._top_geoms))
        return lookup[geom]

    # ----- an articulated arm's servos ------------------------------------------------------
    # What a driver of the arm's servos needs (`ArticulatedSimArm`, or a servo-bus fake that
    # answers for them): one target per servo, in `servos` order (the arm's joints base to
    # wrist, then "gripper"), each a position servo (`kinematics.mjcf`): joint angles in
    # radians (`kinematics.so101` / `kinematics.katana` angles), the gripper's the gap
    # between the fingers in metres. Time passes only in `step`.

    def _park(self) -> None:
        """Puts the arm at its park pose, fingers open, its servos holding there."""
        assert self.mount is not None  # only an articulated arm has servos
        gap = self.mount.open_gap
        self.data.qpos[self._qpos] = (*self.mount.park, gap / 2, gap / 2)
        self.data.ctrl[self._servo_ids] = (*self.mount.park, gap)

    def _by_servo(self, values: np.ndarray) -> np.ndarray:
        """Per-joint values (the arm's joints, then the two fingers') per servo: the fingers'
        summed into the gap's."""
        return np.array([*values[:-2], values[-2:].sum()])

    def _servo_arm(self) -> np.ndarray:
        if self.mount is None:
            raise ArmError("the ideal gripper has no servos: set robot.arm=katana or so101")
        return self._servo_ids

    def set_joint_targets(
        self, targets: Mapping[str, float] | Sequence[float] | np.ndarray
    ) -> None:
        """Sets servo targets: by name (`{"elbow_flex": 0.3, "gripper": 0.0}`, the rest kept)
        or one per servo in `servos` order. A target beyond a servo's range is clamped to it,
        as a servo's angle limits do. ValueError for an unknown name or a wrong count."""
        ids = self._servo_arm()
        if isinstance(targets, Mapping):
            unknown = sorted(set(targets) - set(self.servos))
            if unknown:
                raise ValueError(f"unknown servos {unknown}: this arm has {list(self.servos)}")
            for name, value in targets.items():
                self.data.ctrl[ids[self.servos.index(name)]] = value
            return
        values = np.asarray(targets, dtype=float)
        if values.shape != ids.shape:
            raise ValueError(
                f"{values.shape[0] if values.ndim == 1 else values.shape} targets for "
                f"{len(ids)} servos {list(self.servos)}"
            )
        self.data.ctrl[ids] = values

    def joint_targets(self) -> np.ndarray:
        """The servos' targets now, in `servos` order (clamped to their ranges)."""
        ids = self._servo_arm()
        ranges = self.model.actuator_ctrlrange[ids]
        return np.clip(self.data.ctrl[ids], ranges[:, 0], ranges[:, 1])

    def joint_positions(self) -> np.ndarray:
        """Where each servo is, in `servos` order: joint angles (rad), then the finger gap (m)."""
        self._servo_arm()
        return self._by_servo(self.data.qpos[self._qpos])

    def joint_velocities(self) -> np.ndarray:
        """Each servo's speed, in `servos` order (rad/s; the gap's in m/s)."""
        self._servo_arm()
        return self._by_servo(self.data.qvel[self._dofs])

    def servo_loads(self) -> np.ndarray:
        """Each servo's force, in `servos` order (N m; the gripper's N on the gap): at its
        stall torque (`servo_limits`) it pushes as hard as it can."""
        return self.data.actuator_force[self._servo_arm()].copy()

    def servo_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Each servo's stall force (N m; the gripper's N) and top speed, stall force over
        the joint's damping (rad/s; the gap's m/s), in `servos` order."""
        ids = self._servo_arm()
        force = self.model.actuator_forcerange[ids, 1].copy()
        damping = self.model.dof_damping[self._dofs]
        # the gap is the sum of two slides, each damped: the gap moves at twice a slide's speed
        return force, force / np.array([*damping[:-2], damping[-1] / 2])

    def finger_gap(self) -> float:
        """The gap between the fingers, metres (`mjcf.GAP_MAX` wide open, 0 closed)."""
        return float(self.joint_positions()[-1])

    def gripper_stalled(self, tolerance: float = 0.002) -> bool:
        """Whether the fingers have stopped (under 1 mm/s) more than `tolerance` metres wider
        than the gripper's target: they are closed on something."""
        gap, speed = self.finger_gap(), float(self.joint_velocities()[-1])
        return abs(speed) < 0.001 and gap > float(self.joint_targets()[-1]) + tolerance

    def set_pad_contacts(self, enabled: bool) -> None:
        """Lets the finger pads touch the world (the default), or nothing: the fault
        injector's slipping grasp closes through the block."""
        self._servo_arm()
        contype, conaffinity = self._pad_contacts
        self.model.geom_contype[self._pads] = contype if enabled else 0
        self.model.geom_conaffinity[self._pads] = conaffinity if enabled else 0

    def grasp_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """The grasp site (between the fingertips): its position (3,), table metres, and its
        axes as the columns of a (3, 3) matrix (x: the fingers' closing axis, z: towards the
        wrist)."""
        self._servo_arm()
        site = self._site
        return self.data.site_xpos[site].copy(), self.data.site_xmat[site].reshape(3, 3).copy()

    # ----- the ideal gripper -----------------------------------------------------------------
    # A mocap body moved along straight lines that holds a block through a weld (`SimArm`);
    # `gripper_position` is an articulated arm's grasp site too, the rest is the ideal one's.

    @property
    def gripper_position(self) -> np.ndarray:
        """The gripper's point (the held block's centre): the mocap body's, or the grasp site's."""
        if self.mount is not None:
            return self.grasp_frame()[0]
        return self.data.mocap_pos[self._gripper_mocap].copy()

    def _ideal(self) -> None:
        if self.mount is not None:
            raise ArmError(
                f"the {self.mount.name} has no mocap gripper nor welds: drive its servos "
                "(`ArticulatedSimArm`, `set_joint_targets`)"
            )

    @property
    def gripper_yaw(self) -> float:
        self._ideal()
        return _quat_yaw(self.data.mocap_quat[self._gripper_mocap])

    def move_gripper(self, target: Sequence[float], yaw: float | None = None) -> None:
        """Moves the mocap gripper along a straight line, easing in and out, then dwells.

        The configured speed is the mean speed; the 50 ms dwell lets a held block, which
        follows the gripper through a (stiff but soft) weld, come to rest.
        """
        self._ideal()
        start = self.gripper_position
        goal = np.asarray(target, dtype=float)
        yaw0 = self.gripper_yaw
        yaw1 = yaw0 if yaw is None else yaw
        distance = float(np.linalg.norm(goal - start)) + 0.02 * abs(yaw1 - yaw0)
        n = max(1, math.ceil(distance / (self.config.speed * self.config.timestep)))
        for i in range(1, n + 1):
            f = 3 * (i / n) ** 2 - 2 * (i / n) ** 3  # smoothstep: zero speed at both ends
            self.data.mocap_pos[self._gripper_mocap] = start + f * (goal - start)
            self.data.mocap_quat[self._gripper_mocap] = _yaw_quat(yaw0 + f * (yaw1 - yaw0))
            mujoco.mj_step(self.model, self.data)
        self.step(0.05)

    def grasp(self, reach: float = 0.008) -> str | None:
        """Welds the block between the fingers, if one is there; returns its colour."""
        self._ideal()
        grip = self.gripper_position
        best, best_d = None, reach
        for colour in self.colours:
            pos = self.block_pose(colour).position
            d = float(np.linalg.norm(pos[:2] - grip[:2]))
            if d < best_d and abs(pos[2] - grip[2]) < BLOCK_SIZE / 2:
                best, best_d = colour, d
        if best is None:
            return None
        self._weld(best)
        return best

    def _weld(self, colour: str) -> None:
        eq = self._welds[self.colours.index(colour)]
        body = self._block_ids[self.colours.index(colour)]
        grip = self.model.body("gripper").id
        # relpose: the block's pose in the gripper frame, now (eq_data: anchor, relpos, relquat)
        gq_inv = np.empty(4)
        mujoco.mju_negQuat(gq_inv, self.data.xquat[grip])
        relpos = np.empty(3)
        mujoco.mju_rotVecQuat(relpos, self.data.xpos[body] - self.data.xpos[grip], gq_inv)
        relquat = np.empty(4)
        mujoco.mju_mulQuat(relquat, gq_inv, self.data.xquat[body])
        self.model.eq_data[eq, 0:3] = 0.0
        self.model.eq_data[eq, 3:6] = relpos
        self.model.eq_data[eq, 6:10] = relquat
        self.data.eq_active[eq] = 1
        self.held = colour

    def release(self) -> str | None:
        """Switches the weld off; returns the colour that was held."""
        self._ideal()
        held = self.held
        for eq in self._welds:
            self.data.eq_active[eq] = 0
        self.held = None
        return held


class SimCamera:
    """The overhead camera of the stand-in, with optional pixel noise and light changes."""

    def __init__(self, sim: Sim, seed: int = 0) -> None:
        self.sim = sim
        self.rng = np.random.default_rng(seed)
        self.fail_next = False  # set by the fault injector: the next frame fails

    def snapshot(self) -> np.ndarray:
        """One RGB uint8 frame (480, 640, 3)."""
        if self.fail_next:
            self.fail_next = False
            raise CameraError("simulated camera: frame dropped")
        cfg = self.sim.config
        if cfg.light_jitter > 0:
            self.sim.set_lighting(1.0 + cfg.light_jitter * self.rng.uniform(-1.0, 1.0))
        image = self.sim.render()
        if cfg.image_noise > 0:
            noisy = image + self.rng.normal(0.0, cfg.image_noise, image.shape)
            image = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
        return image


class SimArm:
    """The `Arm` seam on the stand-in: straight-line mocap moves, weld grasps.

    Placement noise: each `reach` while holding a block lands `N(0, placement_noise²)`
    off the commanded x and y, like the real arm's positioning error.
    """

    def __init__(self, sim: Sim, seed: int = 0) -> None:
        self.sim = sim
        self.workspace = sim.workspace
        self.rng = np.random.default_rng(seed)
        self.slip_next = False  # set by the fault injector: the next grasp slips

    def connect(self) -> None:
        """Nothing to open: the stand-in is ready when built."""

    def close(self) -> None:
        """Nothing to close: the simulation outlives the arm."""

    def shutdown(self) -> None:
        """Parks the gripper; the stand-in has no motors to switch off nor a pose to read."""
        self.move_out_of_view()

    def reach(self, x: float, y: float, z: float, yaw: float) -> None:
        self.workspace.check(x, y, z)
        if self.sim.held is not None and self.sim.config.placement_noise > 0:
            dx, dy = self.rng.normal(0.0, self.sim.config.placement_noise, 2)
            x, y = x + dx, y + dy
        self.sim.move_gripper([x, y, z], yaw)

    def _vertical(self, z: float) -> None:
        x, y, _ = self.sim.gripper_position
        self.workspace.check(x, y, z)
        self.sim.move_gripper([x, y, z])

    def move_down(self, z: float) -> None:
        if z > self.sim.gripper_position[2] + 1e-9:
            raise ArmError(f"move_down(z={z}) is above the gripper")
        self._vertical(z)

    def move_up(self, z: float) -> None:
        if z < self.sim.gripper_position[2] - 1e-9:
            raise ArmError(f"move_up(z={z}) is below the gripper")
        self._vertical(z)

    def grasp(self) -> bool:
        if self.slip_next:
            self.slip_next = False
            return False
        return self.sim.grasp() is not None

    def release(self) -> None:
        self.sim.release()
        self.sim.settle()

    def move_out_of_view(self) -> None:
        x, y, _ = self.sim.gripper_position
        park = (0.0, self.workspace.y[0], self.workspace.z[1])
        self.sim.move_gripper([x, y, park[2]])
        self.sim.move_gripper(park)


def calibrate_sim(
    sim: Sim,
    camera: Camera | None = None,
    heights: Sequence[float] = BOARD_HEIGHTS,
    positions: Sequence[tuple[float, float]] | None = None,
) -> Calibration:
    """Calibrates the stand-in's camera the way a user calibrates the rig's: clears the
    blocks off the table, lays the board flat at each of `positions` on a surface at each of
    `heights` (metres), takes a snapshot each time, hides the board, puts the blocks back
    and calls `pipeline.calibration.calibrate`. `camera` defaults to a noiseless view;
    `positions` to `BOARD_POSITIONS`, or where an articulated arm's base leaves the board in
    view (`Mount.boards`)."""
    if positions is None:
        positions = BOARD_POSITIONS if sim.mount is None else sim.mount.boards
    snapshot = camera.snapshot if camera is not None else sim.render
    qpos, qvel = sim.data.qpos.copy(), sim.data.qvel.copy()
    views = []
    try:
        for i, colour in enumerate(sim.colours):  # off the camera's view, on the table
            sim.set_block(colour, 0.45, -0.3 + 0.05 * i, 0.0125)
        for z in heights:
            for x, y in positions:
                sim.show_board(x, y, z + 0.001)  # the 2 mm board lies on the surface at z
                views.append((snapshot(), board_corners(x, y, z + 0.001)))
    finally:
        sim.hide_board()
        sim.data.qpos[:] = qpos
        sim.data.qvel[:] = qvel
        mujoco.mj_forward(sim.model, sim.data)
    return calibrate(views)
