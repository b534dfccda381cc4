"""The port of KNI's Katana 6M180 kinematics (jaxcur/robot/kinematics/katana.py): DK on
hand-computed poses, IK of DK on random joint angles, what IK refuses, and the model's numbers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from jaxcur.robot.kinematics.katana import (
    KATANA_6M180,
    LENGTHS,
    LIMITS,
    Joints,
    Limits,
    Model,
    dk,
    ik,
    ik_solutions,
    reachable,
)

D5 = LENGTHS[2] + LENGTHS[3]  # joint 4 axis to the tool centre point, mm


def wrapped(a: float) -> float:
    return math.remainder(a, 2.0 * math.pi)


def random_joints(rng: np.random.Generator, n: int) -> list[Joints]:
    """`n` motor angles drawn uniformly within `LIMITS`."""
    low = np.minimum(LIMITS.offset, LIMITS.stop)
    high = np.maximum(LIMITS.offset, LIMITS.stop)
    return [tuple(float(v) for v in rng.uniform(low, high)) for _ in range(n)]


def test_dk_of_hand_computed_poses():
    up = dk((1.0, math.pi / 2, math.pi, math.pi, 1.0))  # every link straight up
    assert up[:3] == pytest.approx((0.0, 0.0, 190.0 + 139.0 + D5), abs=1e-9)
    assert up[4] == pytest.approx(0.0, abs=1e-9)
    # upper arm vertical, forearm horizontal along +y (motor 1 at pi/2), gripper straight down
    q = (math.pi / 2, math.pi / 2, 3 * math.pi / 2, math.pi / 2, 1.0)
    assert dk(q) == pytest.approx((0.0, 139.0, 190.0 - D5, math.pi, math.pi, -1.0), abs=1e-9)
    assert any(np.allclose(s, q, atol=1e-9) for s in ik_solutions(dk(q)))
    # the whole arm horizontal along -y (motor 2 at 0), tool pointing the same way
    flat = dk((math.pi / 2, 0.0, math.pi, math.pi, 1.0))
    expected = (0.0, -(190.0 + 139.0 + D5), 0.0, 0.0, math.pi / 2, math.pi - 1.0)
    assert flat == pytest.approx(expected, abs=1e-9)


def test_ik_of_dk_holds_the_joint_angles_and_every_candidate_reaches_the_pose():
    rng = np.random.default_rng(0)
    tested = mirrored = 0
    for q in random_joints(rng, 400):
        pose = dk(q)
        if abs(math.sin(pose[4])) < 1e-3:  # theta near 0 or pi: phi/psi are not unique
            continue
        tested += 1
        candidates = ik_solutions(pose)
        assert any(np.allclose(s, q, atol=1e-9) for s in candidates), (q, candidates)
        chosen = ik(pose, current=q)
        assert chosen is not None and np.allclose(chosen, q, atol=1e-9)
        assert dk(chosen) == pytest.approx(pose, abs=1e-6)
        for s in candidates:
            got = dk(s)
            assert got[:3] == pytest.approx(pose[:3], abs=1e-6)  # mm
            assert got[4] == pytest.approx(pose[4], abs=1e-6)
            assert wrapped(got[5] - pose[5]) == pytest.approx(0.0, abs=1e-6)
            # KNI checks the position only: other candidates tilt the tool the mirrored way
            dphi = abs(wrapped(got[3] - pose[3]))
            assert min(dphi, abs(dphi - math.pi)) < 1e-6
            mirrored += dphi > 1.0
    assert tested > 350 and mirrored > 0


def test_ik_refuses_what_the_arm_cannot_reach():
    assert not reachable((700.0, 0.0, 0.0, 0.0, math.pi / 2, 0.0))  # beyond the 631.8 mm arm
    assert not reachable((0.0, 400.0, -300.0, 0.0, math.pi, 0.0))  # wrist 400 mm out: > 329
    # along +x motor 1 would sit at 0, below its range (0.116, 6.033): only pi is left
    along_x = ik_solutions((250.0, 0.0, -200.0, 0.0, math.pi, 0.0))
    assert along_x and all(q[0] == pytest.approx(math.pi) for q in along_x)
    # the wrist 69 mm from the shoulder: the lengths allow it (> 190 - 139), the elbow does not
    folded = (0.0, 50.0, -350.0, 0.0, math.pi, 0.0)
    unlimited = Limits(offset=(-7.0, 7.0, -7.0, -7.0, -7.0), stop=(7.0, -7.0, 7.0, 7.0, 7.0))
    assert not reachable(folded) and reachable(folded, Model(limits=unlimited))


def test_the_model_is_katana_6m180():
    assert KATANA_6M180.lengths == (190.0, 139.0, 147.3, 155.5)
    assert sum(KATANA_6M180.lengths[2:]) == pytest.approx(1000 * (0.1523 + 0.1505))
    spans = [math.degrees(abs(s - o)) for o, s in zip(LIMITS.offset, LIMITS.stop, strict=True)]
    assert spans == pytest.approx([339.0, 132.0, 245.0, 224.0, 336.0], abs=0.1)
