"""The arms' MuJoCo models (jaxcur/robot/kinematics/mjcf.py) agree with their kinematics,
their servos reach what the inverse kinematics asks, and their fingers hold a cube.

The grasp site, with the joints set directly, is where `so101.forward` and `katana.dk` say
it is; the position actuators, given the joint angles of a target, bring the site there
once the slowest joint has travelled at its speed limit (a few hundred 1 ms steps); and the
fingers close on a 25 mm cube on the floor and lift it 5 cm without a weld, the cube moving
with the grasp site.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import mujoco
import numpy as np
import pytest

from jaxcur.robot.geometry import BLOCK_SIZE
from jaxcur.robot.kinematics import katana, mjcf, so101
from tests.robot.kinematics import test_katana_kinematics, test_so101

Target = tuple[float, float, float, float]  # x, y, z metres in the arm's base frame; yaw
Solver = Callable[[float, float, float, float, tuple[float, ...] | None], tuple[float, ...]]
PLACED = ((0.1, -0.25, 0.0), 0.7)  # a base pose in the world: position, yaw


def katana_top_down(
    x: float, y: float, z: float, yaw: float, current: tuple[float, ...] | None
) -> tuple[float, ...]:
    """KNI's IK for the grasp point at (x, y, z) in the base plate's frame, the tool
    straight down with its closing axis (the tool x axis) at `yaw`."""
    arm_x, arm_y, arm_z = 1000 * x, 1000 * y, 1000 * (z - katana.BASE_HEIGHT)
    phi = katana.atan1(arm_x, arm_y) + math.pi / 2  # what KNI's IK imposes
    q = katana.ik((arm_x, arm_y, arm_z, phi, math.pi, phi - yaw), current=current)
    assert q is not None, (x, y, z, yaw)
    return q


def so101_top_down(
    x: float, y: float, z: float, yaw: float, current: tuple[float, ...] | None
) -> tuple[float, ...]:
    q = so101.inverse(x, y, z, yaw, current)
    assert q is not None, (x, y, z, yaw)
    return q


ARMS: dict[str, tuple[Callable[..., mjcf.ArmModel], Solver, Target, Target]] = {
    # the arm, its top-down IK, a cube's place (its centre) and a second target
    "so101": (
        mjcf.so101,
        so101_top_down,
        (0.2, 0.03, BLOCK_SIZE / 2, 0.0),
        (0.15, -0.08, 0.06, 0.9),
    ),
    "katana": (
        mjcf.katana,
        katana_top_down,
        (0.05, 0.15, BLOCK_SIZE / 2, 0.0),
        (-0.06, 0.2, 0.08, 0.5),
    ),
}


@functools.cache
def compiled(
    name: str, cube: bool = False, placed: bool = False
) -> tuple[mjcf.ArmModel, mujoco.MjModel]:
    build, _, target, _ = ARMS[name]
    arm = build(*PLACED) if placed else build()
    xml = mjcf.scene(arm, cube=target[:3] if cube else None)
    return arm, mujoco.MjModel.from_xml_string(xml)


class Rig:
    """A model and its data, with the arm's joints, actuators and grasp site looked up."""

    def __init__(self, name: str, cube: bool = False, placed: bool = False) -> None:
        self.arm, self.model = compiled(name, cube, placed)
        self.data = mujoco.MjData(self.model)
        self.qpos = [self.model.joint(j).qposadr[0] for j in self.arm.joints]
        self.fingers = [self.model.joint(j).qposadr[0] for j in mjcf.FINGER_JOINTS]
        self.ctrl = [self.model.actuator(a).id for a in self.arm.actuators]
        self.site = self.model.site(mjcf.GRASP_SITE).id

    def pose(self, q: tuple[float, ...], gap: float) -> None:
        """Put the arm at `q`, the fingers `gap` apart, and command it to stay there."""
        self.data.qpos[self.qpos] = q
        self.data.qpos[self.fingers] = gap / 2
        self.data.ctrl[self.ctrl] = (*q, gap)
        mujoco.mj_forward(self.model, self.data)

    def step(self, n: int) -> None:
        mujoco.mj_step(self.model, self.data, nstep=n)

    @property
    def grasp(self) -> np.ndarray:
        return self.data.site_xpos[self.site].copy()

    @property
    def frame(self) -> np.ndarray:
        return self.data.site_xmat[self.site].reshape(3, 3).copy()


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


# --- the models and the kinematics agree ----------------------------------------------------


@pytest.mark.parametrize("placed", [False, True])
def test_the_so101_grasp_site_is_where_forward_puts_it(placed: bool) -> None:
    rig = Rig("so101", placed=placed)
    (origin, yaw0) = PLACED if placed else ((0.0, 0.0, 0.0), 0.0)
    rng = np.random.default_rng(10)
    for q in test_so101.random_joints(rng, 300):
        rig.pose(q, mjcf.GAP_MAX)
        x, y, z, yaw = so101.forward(q)
        assert rig.grasp == pytest.approx(np.asarray(origin) + rz(yaw0) @ (x, y, z), abs=1e-6)
        closing = rig.frame[:, 0]
        if math.hypot(closing[0], closing[1]) > 0.1:  # the closing axis is not vertical
            heading = math.atan2(closing[1], closing[0])
            assert abs(math.remainder(heading - yaw - yaw0, 2 * math.pi)) < 1e-6


@pytest.mark.parametrize("placed", [False, True])
def test_the_katana_grasp_site_is_where_dk_puts_it(placed: bool) -> None:
    """Position and the whole tool frame: KNI's Z-X-Z angles, turned so z points back."""
    rig = Rig("katana", placed=placed)
    (origin, yaw0) = PLACED if placed else ((0.0, 0.0, 0.0), 0.0)
    rng = np.random.default_rng(11)
    for q in test_katana_kinematics.random_joints(rng, 300):
        rig.pose(q, mjcf.GAP_MAX)
        x, y, z, phi, theta, psi = katana.dk(q)
        point = np.array((x, y, z + 1000 * katana.BASE_HEIGHT)) / 1000
        assert rig.grasp == pytest.approx(np.asarray(origin) + rz(yaw0) @ point, abs=1e-6)
        if abs(math.sin(theta)) > 1e-3:  # theta near 0 or pi: phi and psi are not unique
            tool = rz(yaw0) @ rz(phi) @ rx(theta) @ rz(psi) @ rx(math.pi)
            assert rig.frame == pytest.approx(tool, abs=1e-6)


@pytest.mark.parametrize("name", ARMS)
def test_the_actuators_follow_the_joints_and_their_limits(name: str) -> None:
    rig = Rig(name)
    model = rig.model
    assert len(rig.arm.actuators) == model.nu == len(rig.arm.joints) + 1
    for i, joint in enumerate(rig.arm.joints):
        actuator = model.actuator(rig.arm.actuators[i])
        assert actuator.trntype[0] == mujoco.mjtTrn.mjTRN_JOINT
        assert model.joint(actuator.trnid[0]).name == joint
        assert actuator.ctrlrange == pytest.approx(model.joint(joint).range)
        assert actuator.forcerange[1] > 0 and actuator.gainprm[0] > 0
    if name == "so101":
        assert [tuple(model.joint(j).range) for j in rig.arm.joints] == list(
            zip(so101.LIMITS.lower, so101.LIMITS.upper, strict=True)
        )
    gripper = model.actuator("gripper")
    assert gripper.trntype[0] == mujoco.mjtTrn.mjTRN_TENDON
    assert gripper.ctrlrange == pytest.approx((0.0, mjcf.GAP_MAX))
    assert model.neq == 1 and model.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT  # no weld anywhere


@pytest.mark.parametrize("name", ARMS)
def test_the_gripper_ctrl_is_the_gap_between_the_fingers(name: str) -> None:
    _, solve, target, _ = ARMS[name]
    rig = Rig(name)
    rig.pose(solve(*target, None), mjcf.GAP_MAX)
    for gap in (0.03, 0.0, 0.012):
        rig.data.ctrl[rig.ctrl[-1]] = gap
        rig.step(800)  # the Katana's fingers close at 6 cm/s
        left, right = rig.data.qpos[rig.fingers]
        assert left + right == pytest.approx(gap, abs=2e-4)
        assert left == pytest.approx(right, abs=1e-6)


# --- the servos -------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ARMS)
def test_the_servos_bring_the_grasp_point_to_an_ik_target(name: str) -> None:
    """From one target's joint angles, the other's as ctrl. Each joint turns at most at its
    speed limit (stall torque over damping), so the move takes the slowest joint's travel
    time T; 0.25 s after T the joints are there (the SO-101's within its servos' sag), and
    so is the grasp point."""
    _, solve, start, goal = ARMS[name]
    rig = Rig(name)
    q_start = solve(*start, None)
    q_goal = solve(*goal, q_start)
    dofs = [rig.model.joint(j).dofadr[0] for j in rig.arm.joints]
    speed = rig.model.actuator_forcerange[rig.ctrl[:-1], 1] / rig.model.dof_damping[dofs]
    travel = np.max(np.abs(np.subtract(q_goal, q_start)) / speed)  # seconds
    steps = round(travel / rig.model.opt.timestep)
    assert 100 < steps < 700
    rig.pose(q_start, mjcf.GAP_MAX)
    rig.data.ctrl[rig.ctrl[:-1]] = q_goal
    rig.step(round(0.8 * steps))
    assert np.abs(rig.data.qpos[rig.qpos] - q_goal).max() > 0.05  # the speed limit holds
    rig.step(steps - round(0.8 * steps) + 250)
    assert rig.data.qpos[rig.qpos] == pytest.approx(q_goal, abs=1e-3)
    assert rig.grasp == pytest.approx(goal[:3], abs=5e-4)
    assert np.abs(rig.data.qvel).max() < 1e-2  # at rest


# --- a grasp by friction --------------------------------------------------------------------


class Lifted(NamedTuple):
    cube: np.ndarray  # [3] the cube's displacement since the grasp, m
    grasp: np.ndarray  # [3] the grasp site's
    drift: np.ndarray  # [steps] the cube's distance from where the grasp site carries it
    touching: set[str]  # the geoms touching the cube at the end


def lift(name: str, close: bool, yaw: float = 0.0) -> Lifted:
    """Grasp the cube where it rests, the closing axis at `yaw` (fingers closed, or left
    open), raise the grasp point 5 cm in 0.5 s along top-down IK targets and hold 0.3 s."""
    _, solve, (x, y, z, _), _ = ARMS[name]
    rig = Rig(name, cube=True)
    cube = rig.model.body("cube").id
    q = solve(x, y, z, yaw, None)
    rig.pose(q, mjcf.GAP_MAX)  # the open fingers straddle the cube
    rig.step(200)
    rig.data.ctrl[rig.ctrl[-1]] = 0.0 if close else mjcf.GAP_MAX
    rig.step(300)
    cube_0, grasp_0 = rig.data.xpos[cube].copy(), rig.grasp
    drift = []
    for k in range(1, 801):
        s = min(k / 500, 1.0)
        q = solve(x, y, z + 0.05 * s * s * (3 - 2 * s), yaw, q)
        rig.data.ctrl[rig.ctrl[:-1]] = q
        rig.step(1)
        drift.append(np.linalg.norm(rig.data.xpos[cube] - cube_0 - (rig.grasp - grasp_0)))
    contacts = rig.data.contact[: rig.data.ncon]
    touching = {
        rig.model.geom(int(g)).name
        for pair in zip(contacts.geom1, contacts.geom2, strict=True)
        if rig.model.geom("cube").id in pair
        for g in pair
    } - {"cube"}
    return Lifted(rig.data.xpos[cube] - cube_0, rig.grasp - grasp_0, np.array(drift), touching)


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2])
@pytest.mark.parametrize("name", ARMS)
def test_the_fingers_lift_a_cube_by_friction(name: str, yaw: float) -> None:
    lifted = lift(name, close=True, yaw=yaw)
    assert lifted.grasp == pytest.approx((0.0, 0.0, 0.05), abs=5e-4)
    assert lifted.cube == pytest.approx((0.0, 0.0, 0.05), abs=2e-3)
    assert lifted.drift.max() < 2e-3  # the cube moved with the grasp site all the way
    assert lifted.touching == {"finger_left_pad", "finger_right_pad"}  # held by the pads alone


@pytest.mark.parametrize("name", ARMS)
def test_open_fingers_leave_the_cube_on_the_floor(name: str) -> None:
    lifted = lift(name, close=False)
    assert lifted.grasp[2] == pytest.approx(0.05, abs=5e-4)
    assert np.linalg.norm(lifted.cube) < 1e-3
    assert lifted.touching == {"floor"}
