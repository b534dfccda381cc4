"""The SO-101's kinematics (jaxcur/robot/kinematics/so101.py): forward kinematics on
hand-computed poses and against a plain chain of the published body frames, the top-down
inverse round trip on a grid, what the inverse refuses, and which solution it picks.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from jaxcur.robot.kinematics import so101
from jaxcur.robot.kinematics.so101 import FRAMES, LIMITS, Joints, Limits, forward, inverse

UNLIMITED = Limits(lower=(-4.0,) * 5, upper=(4.0,) * 5)


def random_joints(rng: np.random.Generator, n: int) -> list[Joints]:
    """`n` joint angles drawn uniformly within `LIMITS`."""
    return [tuple(float(v) for v in rng.uniform(LIMITS.lower, LIMITS.upper)) for _ in range(n)]


def quat_matrix(quat: tuple[float, ...]) -> np.ndarray:
    w, x, y, z = np.asarray(quat) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def chain(q: Joints) -> tuple[np.ndarray, np.ndarray]:
    """The grasp point and the gripper frame's rotation, by composing `FRAMES` one body at a
    time, each joint turning its body about z: the published model, read literally."""
    rotation, point = np.eye(3), np.zeros(3)
    for frame, angle in zip(FRAMES, q, strict=True):
        c, s = math.cos(angle), math.sin(angle)
        point = point + rotation @ np.array(frame.pos)
        rotation = rotation @ quat_matrix(frame.quat) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return point + rotation @ np.array([0.0, 0.0, -so101.FINGERTIP]), rotation


def yaw_error(a: float, b: float) -> float:
    """|a - b| modulo pi: a parallel gripper's yaw and yaw + pi are the same grasp."""
    return abs(math.remainder(a - b, math.pi))


def test_forward_of_hand_computed_poses():
    # every joint at zero: upper arm steep, forearm and gripper straight ahead along +x
    x, y, z, _ = forward((0.0, 0.0, 0.0, 0.0, 0.0))
    ahead = 0.0388353 + 0.0303992 + 0.028 + 0.1349 + 0.0611 + 0.0981274
    assert (x, y, z) == pytest.approx(
        (ahead, -0.0182778 + 0.0181, 0.0624 + 0.0542 + 0.11257 + 0.0052)
    )
    # upper arm vertical, forearm horizontal, tool straight down, turned by the pan
    up = math.atan2(0.11257, 0.028)  # the upper arm's elevation at zero
    lift = up - math.pi / 2
    elbow = math.atan2(0.0052, 0.1349) - lift
    flex = math.pi / 2 - lift - elbow
    pan, roll = 0.5, 0.3
    x, y, z, yaw = forward((pan, lift, elbow, flex, roll))
    reach = 0.0303992 + math.hypot(0.1349, 0.0052)
    lateral = -0.0182778 + 0.0181
    expected_x = 0.0388353 + math.cos(pan) * reach + math.sin(pan) * lateral
    expected_y = -math.sin(pan) * reach + math.cos(pan) * lateral
    expected_z = 0.0624 + 0.0542 + math.hypot(0.11257, 0.028) - 0.0611 - 0.0981274
    assert (x, y, z) == pytest.approx((expected_x, expected_y, expected_z), abs=1e-12)
    twist = 2 * math.atan2(0.0172091, 0.706897)  # the new calibration's roll zero
    assert yaw == pytest.approx(roll - twist - pan, abs=1e-12)


def test_forward_is_the_published_chain():
    rng = np.random.default_rng(0)
    for q in random_joints(rng, 300):
        point, rotation = chain(q)
        x, y, z, yaw = forward(q)
        assert (x, y, z) == pytest.approx(tuple(point), abs=1e-12)
        closing = rotation[:, 0]  # the gripper frame's x axis
        if math.hypot(closing[0], closing[1]) > 0.1:
            assert abs(math.remainder(math.atan2(closing[1], closing[0]) - yaw, 2 * math.pi)) < 1e-9


GRID = list(
    itertools.product(
        np.linspace(0.08, 0.32, 9),  # x
        np.linspace(-0.24, 0.24, 9),  # y
        (0.0125, 0.03, 0.06, 0.09),  # z: a floor block's centre and above
        (-3.0, -1.2, 0.0, 0.7, 2.0),  # yaw
    )
)


def test_inverse_round_trips_on_a_grid_of_top_down_targets():
    reached = 0
    for x, y, z, yaw in GRID:
        found = so101.solutions(x, y, z, yaw)
        assert bool(found) == so101.reachable(x, y, z, yaw)
        assert (inverse(x, y, z, yaw) is None) == (not found)
        reached += bool(found)
        for q in found:
            lo, hi = np.array(LIMITS.lower), np.array(LIMITS.upper)
            assert np.all(lo <= q) and np.all(q <= hi)
            gx, gy, gz, gyaw = forward(q)
            assert (gx, gy, gz) == pytest.approx((x, y, z), abs=1e-9)
            assert yaw_error(gyaw, yaw) < 1e-9
            assert q[1] + q[2] + q[3] == pytest.approx(math.pi / 2, abs=1e-12)  # tool down
            _, rotation = chain(q)
            assert rotation[:, 2] == pytest.approx((0.0, 0.0, 1.0), abs=1e-9)  # roll axis up
    assert reached > len(GRID) / 3


def turned(q: Joints, yaw: float) -> bool:
    """Whether the grasp of `q` has the yaw `yaw + pi` rather than `yaw` (modulo 2 pi)."""
    return abs(math.remainder(forward(q)[3] - yaw, 2 * math.pi)) > math.pi / 2


def test_yaw_and_yaw_plus_pi_are_both_offered():
    x, y, z = 0.2, 0.0, 0.03
    found = so101.solutions(x, y, z, 1.0)
    assert {turned(q, 1.0) for q in found} == {False, True}
    assert not turned(found[0], 1.0)  # yaw before yaw + pi
    # a yaw whose roll falls in the roll's dead band (beyond 2.84 and -2.74) is served at
    # yaw + pi only
    pan = found[0][0]
    yaw = math.pi - pan - so101.ROLL_TWIST
    found = so101.solutions(x, y, z, yaw)
    assert found and all(turned(q, yaw) for q in found)


def test_inverse_refuses_what_the_arm_cannot_reach():
    far = (0.5, 0.0, 0.0125)  # 0.46 m from the pan axis: the arm spans 0.44
    high = (0.2, 0.0, 0.4)  # the wrist 0.56 m up
    for target in (far, high):
        assert not so101.reachable(*target, 0.0, UNLIMITED)
        assert inverse(*target, 0.0) is None


def test_inverse_refuses_what_the_joint_limits_exclude():
    # straight down at 0.12 m the wrist would have to flex beyond its 95 degrees
    assert not so101.reachable(0.19, 0.0, 0.12, 0.0)
    assert so101.reachable(0.19, 0.0, 0.12, 0.0, UNLIMITED)
    wanted = so101.solutions(0.19, 0.0, 0.12, 0.0, UNLIMITED)[0]
    assert abs(wanted[3]) > LIMITS.upper[3]
    # behind the base the pan would have to turn beyond its 110 degrees
    assert not so101.reachable(-0.15, 0.0, 0.03, 0.0)
    assert so101.reachable(-0.15, 0.0, 0.03, 0.0, UNLIMITED)


def test_the_solution_nearest_current_is_chosen():
    x, y, z, yaw = 0.16, 0.05, 0.03, 0.4
    found = so101.solutions(x, y, z, yaw, UNLIMITED)
    assert len(found) >= 4  # elbow up and down, yaw and yaw + pi
    assert inverse(x, y, z, yaw, limits=UNLIMITED) == found[0]
    rng = np.random.default_rng(3)
    for q in found:
        near = tuple(float(v) for v in np.asarray(q) + rng.uniform(-0.05, 0.05, 5))
        assert inverse(x, y, z, yaw, current=near, limits=UNLIMITED) == q


def test_the_model_is_the_published_so101():
    assert so101.JOINTS == (
        "shoulder_pan",
        "shoulder_lift",
        "elbow_flex",
        "wrist_flex",
        "wrist_roll",
    )
    assert [f.name for f in FRAMES] == ["shoulder", "upper_arm", "lower_arm", "wrist", "gripper"]
    assert LIMITS.lower == (-1.91986, -1.74533, -1.69, -1.65806, -2.74385)
    assert LIMITS.upper == (1.91986, 1.74533, 1.45, 1.65806, 2.84121)
    assert math.degrees(so101.ROLL_TWIST) == pytest.approx(2.789, abs=1e-3)
    # the gripper's quaternion turns its z axis onto the wrist's y axis: the tool's direction
    assert quat_matrix(FRAMES[4].quat)[:, 2] == pytest.approx((0.0, 1.0, 0.0), abs=1e-9)


def test_the_top_down_workspace_is_a_ring_below_009_m():
    """The module docstring's reach: every yaw (or yaw + pi) from 0.055 to 0.27 m from the
    pan axis at a floor block's centre, 0.09 to 0.24 m at a 2-stack's top block, none at
    0.1 m and above."""
    yaws = np.linspace(-math.pi, math.pi, 13)

    def ring(z: float, radii: np.ndarray) -> list[bool]:
        pan_x, pan_y = so101.PAN_AXIS
        return [all(so101.reachable(pan_x + r, pan_y, z, yaw) for yaw in yaws) for r in radii]

    assert ring(0.0125, np.array([0.05, 0.055, 0.15, 0.27, 0.28])) == [
        False,
        True,
        True,
        True,
        False,
    ]
    assert ring(0.0625, np.array([0.085, 0.09, 0.2375, 0.245])) == [False, True, True, False]
    assert not any(any(ring(z, np.arange(0.0, 0.45, 0.005))) for z in (0.1, 0.12))
