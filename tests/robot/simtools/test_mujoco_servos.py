"""Physics behind the fake bus (`simtools.mujoco_servos`): the unit conversions and the
wall-clock stepping against a driver in NumPy on a clock the test turns; then hardware in
the loop with no hardware, `SO101Arm` -> `FeetechBus` -> pty -> `FakeFeetechBus` ->
`MujocoServos` -> a MuJoCo SO-101 built here from `mjcf.so101()` and `mjcf.scene()` (the
driver below, over `mujoco.MjData`, is the protocol the stand-in's `Sim` is to offer):
a reach puts the MuJoCo grasp site at the target, and a grasp holds a cube or closes on
nothing, as the arm reads them through the bus.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time

import mujoco
import numpy as np
import pytest

from jaxcur.robot.backends.feetech_calibration import (
    percent_to_ticks,
    radians_to_ticks,
    save_calibration,
    ticks_to_radians,
)
from jaxcur.robot.backends.so101 import BASE, SO101Arm, SO101Config
from jaxcur.robot.geometry import BLOCK_SIZE
from jaxcur.robot.kinematics import mjcf
from jaxcur.robot.simtools.fake_feetech import FakeFeetechBus
from jaxcur.robot.simtools.mujoco_servos import JointDriver, MujocoServos
from tests.robot.backends.test_so101 import calibration


class Clock:
    """Time that passes only when the test says so."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class Follower:
    """A driver in NumPy: each quantity moves towards its target at `rate` units per second;
    records the seconds of every step."""

    def __init__(self, rate: float = 1.0) -> None:
        self.rate = rate
        self.targets = np.zeros(6)
        self.positions = np.zeros(6)
        self.steps: list[float] = []
        self.seen: list[float] = []

    def set_joint_targets(self, targets: np.ndarray) -> None:
        self.targets = np.array(targets, dtype=float)
        self.seen.append(self.targets[1])  # the shoulder lift's, for the speed test

    def joint_positions(self) -> np.ndarray:
        return self.positions.copy()

    def step(self, seconds: float) -> None:
        self.steps.append(seconds)
        gap = self.targets - self.positions
        self.positions += np.clip(gap, -self.rate * seconds, self.rate * seconds)


def test_goals_become_targets_and_positions_come_back_as_ticks():
    cal = calibration()
    clock, driver = Clock(), Follower(rate=0.0)  # it moves only where the test puts it
    servos = MujocoServos(driver, cal, clock=clock).servos
    assert sorted(servos) == [1, 2, 3, 4, 5, 6]
    elbow, gripper = cal["elbow_flex"], cal["gripper"]
    assert servos[3].present_position() == radians_to_ticks(0.0, elbow)  # qpos 0: mid-range
    assert servos[6].present_position() == gripper.range_min  # gap 0: 0 % of its range
    for servo in servos.values():
        servo.torque(True)
    servos[3].write_goal(2500)
    servos[6].write_goal(percent_to_ticks(50.0, gripper))
    clock.now = 0.01
    servos[3].present_position()  # a call steps the physics first
    assert driver.targets[2] == pytest.approx(ticks_to_radians(2500, elbow))
    assert driver.targets[5] == pytest.approx(0.5 * mjcf.GAP_MAX)
    assert driver.targets[[0, 1, 3, 4]] == pytest.approx(0.0)
    driver.positions[2] = ticks_to_radians(2400, elbow)
    driver.positions[5] = 0.25 * mjcf.GAP_MAX
    clock.now = 0.011  # read after the next step
    assert servos[3].present_position() == 2400
    assert servos[6].present_position() == percent_to_ticks(25.0, gripper)
    inverted = dict(cal) | {"gripper": dataclasses.replace(gripper, drive_mode=1)}
    flipped = MujocoServos(Follower(), inverted, clock=clock).servos
    assert flipped[6].present_position() == gripper.range_max  # gap 0 is 0 %: range_max


def test_the_physics_steps_in_whole_timesteps_of_wall_time():
    clock, driver = Clock(), Follower(rate=1.0)
    servos = MujocoServos(driver, calibration(), clock=clock).servos
    clock.now = 0.0004
    servos[1].present_position()
    assert driver.steps == []  # less than a timestep has passed
    clock.now = 0.0031
    servos[1].present_position()
    assert driver.steps == [pytest.approx(0.003)]  # three, the remainder kept
    clock.now = 0.0041
    servos[1].present_position()
    assert driver.steps[-1] == pytest.approx(0.001) and len(driver.steps) == 2


def test_velocity_is_measured_and_torque_off_holds_where_it_is():
    cal = calibration()
    clock, driver = Clock(), Follower(rate=0.5)  # rad/s
    servos = MujocoServos(driver, cal, clock=clock).servos
    servos[2].write_goal(radians_to_ticks(1.0, cal["shoulder_lift"]))
    clock.now = 0.5
    assert servos[2].present_position() == radians_to_ticks(0.0, cal["shoulder_lift"])
    assert driver.targets[1] == 0.0  # no torque: the target is where it is
    servos[2].torque(True)  # drives to the goal written meanwhile, as a real servo does
    clock.now = 1.0
    servos[2].present_position()
    assert driver.positions[1] == pytest.approx(0.25)
    ticks_per_second = 0.5 * 4095 / (2 * math.pi)
    assert servos[2].present_velocity() == round(ticks_per_second)
    assert servos[2].present_load() == 0
    servos[2].torque(False)
    clock.now = 2.0
    servos[2].present_position()
    assert driver.positions[1] == pytest.approx(0.25) and driver.targets[1] == pytest.approx(0.25)


def test_a_servo_runs_to_its_goal_at_its_goal_velocity():
    """Goal_Velocity (ticks/s) moves the actuator's target towards the goal at that speed,
    a chunk at a time; 0 is the servo's top speed (the target jumps to the goal)."""
    cal = calibration()
    clock, driver = Clock(), Follower(rate=100.0)  # the driver keeps up with any target
    servos = MujocoServos(driver, cal, clock=clock).servos
    lift = cal["shoulder_lift"]
    servos[2].torque(True)
    servos[2].write_speed(400)  # ticks/s
    start = servos[2].present_position()
    servos[2].write_goal(start + 200)
    clock.now = 0.25
    assert servos[2].present_position() == pytest.approx(start + 100, abs=1)  # halfway
    step = 400 * 2 * math.pi / 4095 * 0.005  # rad a 5 ms chunk
    assert np.diff(driver.seen)[-1] == pytest.approx(step, rel=1e-6)
    clock.now = 1.0
    assert servos[2].present_position() == start + 200  # arrived, and stays
    servos[2].write_speed(0)
    servos[2].write_goal(start - 300)
    clock.now = 1.005
    servos[2].present_position()
    assert driver.targets[1] == pytest.approx(ticks_to_radians(start - 300, lift))


# --- hardware in the loop, with MuJoCo ------------------------------------------------------


class MjDriver:
    """`JointDriver` over `mujoco.MjData`: an SO-101 at the rig's base pose (the table is
    MuJoCo's floor), optionally a 25 mm cube centred at `cube`."""

    def __init__(self, cube: tuple[float, float, float] | None = None) -> None:
        self.arm = mjcf.so101((BASE.x, BASE.y, BASE.z), BASE.yaw)
        self.model = mujoco.MjModel.from_xml_string(mjcf.scene(self.arm, cube=cube))
        self.data = mujoco.MjData(self.model)
        self.qpos = [self.model.joint(j).qposadr[0] for j in self.arm.joints]
        self.fingers = [self.model.joint(j).qposadr[0] for j in mjcf.FINGER_JOINTS]
        self.ctrl = [self.model.actuator(a).id for a in self.arm.actuators]
        self.site = self.model.site(mjcf.GRASP_SITE).id
        mujoco.mj_forward(self.model, self.data)

    def set_joint_targets(self, targets: np.ndarray) -> None:
        self.data.ctrl[self.ctrl] = targets

    def joint_positions(self) -> np.ndarray:
        return np.array([*self.data.qpos[self.qpos], self.data.qpos[self.fingers].sum()])

    def step(self, seconds: float) -> None:
        mujoco.mj_step(self.model, self.data, nstep=round(seconds / self.model.opt.timestep))

    def grasp_site(self) -> np.ndarray:
        return self.data.site_xpos[self.site].copy()

    def body(self, name: str) -> np.ndarray:
        return self.data.xpos[self.model.body(name).id].copy()


class Physical:
    """The arm, on the fake bus, on MuJoCo: `arm`, `driver`, `servos`."""

    def __init__(self, tmp_path, cube: tuple[float, float, float] | None = None) -> None:
        cal = calibration()
        path = tmp_path / "follower.json"
        save_calibration(cal, path)
        self.driver = MjDriver(cube)
        self.servos = MujocoServos(self.driver, cal, timestep=self.driver.model.opt.timestep)
        self.fake = FakeFeetechBus(self.servos.servos, calibration=cal)
        config = SO101Config(port=self.fake.port, calibration=str(path), bus_timeout=0.05)
        self.arm = SO101Arm(config)

    def settle(self, seconds: float) -> None:
        """Lets `seconds` of wall (and physics) time pass with nobody polling."""
        time.sleep(seconds)
        self.servos.advance()

    def close(self) -> None:
        self.arm.close()
        self.fake.close()


def test_a_reach_through_the_bus_puts_the_mujoco_grasp_site_at_the_target(tmp_path):
    """As the move returns every joint is within 8 ticks (`tolerance`) of its goal, which
    puts the grasp site within 5 mm (3.5 mm measured); once the servos settle, within
    0.5 mm (0.26 mm measured: the servos' sag under gravity)."""
    rig = Physical(tmp_path)
    try:
        rig.arm.connect()
        rig.arm.move_out_of_view()  # from qpos 0: one joint-space move
        for target in ((0.05, 0.03, 0.06, 0.4), (-0.07, -0.04, 0.02, -1.0)):
            rig.arm.reach(*target)
            rig.servos.advance()
            assert np.linalg.norm(rig.driver.grasp_site() - target[:3]) < 0.005  # arrived
            rig.settle(0.3)
            assert np.linalg.norm(rig.driver.grasp_site() - target[:3]) < 0.0005  # at rest
            assert rig.arm.position()[:3] == pytest.approx(target[:3], abs=0.0005)
    finally:
        rig.close()


def test_a_grasp_through_the_bus_holds_a_cube_and_closes_on_nothing(tmp_path):
    """Pick the cube where it rests (its centre at table (0.03, 0.02)): the fingers stop on
    it, the arm reads a block held, and the cube rises with the grasp site; released and
    closed again on nothing, the arm reads empty."""
    x, y = 0.03, 0.02
    rig = Physical(tmp_path, cube=(x, y, BLOCK_SIZE / 2))
    try:
        rig.arm.connect()
        rig.arm.reach(x, y, 0.08, 0.0)
        rig.arm.move_down(BLOCK_SIZE / 2)
        assert rig.arm.grasp() is True
        gap = rig.driver.joint_positions()[5]
        assert gap == pytest.approx(BLOCK_SIZE, abs=0.001)  # stopped on the cube's faces
        rig.arm.move_up(0.08)
        rig.settle(0.2)
        cube, site = rig.driver.body("cube"), rig.driver.grasp_site()
        assert cube[2] > BLOCK_SIZE / 2 + 0.05  # lifted off the floor
        assert np.linalg.norm(cube - site) < 0.006
        rig.arm.move_down(BLOCK_SIZE / 2 + 0.001)
        rig.arm.release()
        rig.arm.move_up(0.08)
        rig.settle(0.2)
        assert rig.driver.body("cube")[2] == pytest.approx(BLOCK_SIZE / 2, abs=0.001)  # put down
        assert rig.arm.grasp() is False
        assert rig.driver.joint_positions()[5] < 0.002
    finally:
        rig.close()


def test_the_physics_keeps_up_with_the_wall_clock(tmp_path):
    """What the servos' wall-clock stepping rests on: the arm model steps faster than real
    time here, so a bus poll never waits on the physics for long."""
    driver: JointDriver = MjDriver()
    start = time.perf_counter()
    driver.step(1.0)
    assert time.perf_counter() - start < 0.5


def test_a_descent_through_the_bus_keeps_the_fingers_on_its_line(tmp_path):
    """The waypoints' synchronised speeds (each joint's Goal_Velocity in proportion to its
    turn) keep the grasp site within 8 mm of the vertical line of a 2 cm-waypoint descent,
    sampled as it goes: 1-2 mm measured on a quiet machine, up to 5 mm under load (a joint
    within `tolerance`, 8 ticks, of its goal is up to 2.5 mm off at this reach); 16 mm with
    one speed for all joints."""
    rig = Physical(tmp_path)
    stop = threading.Event()
    try:
        rig.arm.connect()
        for x, y, yaw in ((0.0, 0.0, 1.57), (-0.07, 0.04, 0.0), (0.07, -0.04, 0.7)):
            rig.arm.reach(x, y, 0.08, yaw)
            samples: list[np.ndarray] = []
            stop.clear()

            def sample(samples: list[np.ndarray] = samples) -> None:
                while not stop.is_set():
                    with rig.servos.held():
                        samples.append(rig.driver.grasp_site())
                    time.sleep(0.002)

            thread = threading.Thread(target=sample)
            thread.start()
            rig.arm.move_down(BLOCK_SIZE / 2)
            stop.set()
            thread.join()
            site = np.array(samples)
            assert len(site) > 20
            assert np.hypot(site[:, 0] - x, site[:, 1] - y).max() < 0.008
            rig.arm.move_up(0.08)
    finally:
        stop.set()
        rig.close()
