"""What a Katana 6M180 can reach, through a port of KNI's own IK (robot/kinematics/katana.py).

Checks the Katana section of jaxcur/configs/robot/katana.yaml: its workspace box and park pose
must be reachable with its base, pitch and yaw offset, for every yaw the play loop sends (or
yaw + pi, which `KatanaArm` retries), and the adapter's table frame round-trips through the
port. It also pins down why the config tilts the gripper: no configuration covers the whole
play area straight down from grasp height to travel height. The port itself is tested in
tests/robot/kinematics/test_katana_kinematics.py.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import pytest
import yaml

from jaxcur.config import from_mapping
from jaxcur.robot.backends.katana import BasePose, KatanaConfig, arm_to_table, table_to_arm
from jaxcur.robot.kinematics import katana
from jaxcur.robot.kinematics.katana import (
    KATANA_6M180,
    LIMITS,
    Joints,
    Limits,
    Model,
    dk,
    ik,
    ik_solutions,
    reachable,
)
from jaxcur.robot.pipeline.motor import MotorConfig

ROOT = Path(__file__).resolve().parents[3]
PLAY_X, PLAY_Y = 0.14, 0.10  # the play area: |x| <= 0.14, |y| <= 0.10 (table metres)
GRASP_Z, TRAVEL_Z = 0.0125, 0.15  # a 25 mm cube's centre on the floor; travel height and above
YAWS = (-math.pi / 4, -math.pi / 8, 0.0, math.pi / 8, math.pi / 4)


def config() -> KatanaConfig:
    raw = yaml.safe_load((ROOT / "jaxcur/configs/robot/katana.yaml").read_text())
    return from_mapping(KatanaConfig, raw["katana"], "katana")


def reaches(cfg: KatanaConfig, x: float, y: float, z: float, yaw: float) -> bool:
    """KNI finds an IK solution at `yaw` or, as `KatanaArm` retries, at `yaw + pi`, with the
    config's pitch."""
    return any(
        reachable(table_to_arm(x, y, z, yaw + flip, cfg.base, cfg.pitch, cfg.yaw_offset))
        for flip in (0.0, math.pi)
    )


def unreached(cfg: KatanaConfig, points: Iterable[Sequence[float]]) -> list[tuple[float, ...]]:
    """The (x, y, z, yaw) of `points` x `YAWS` that `reaches` cannot reach."""
    return [
        (round(x, 4), round(y, 4), round(z, 4), round(yaw, 4))
        for x, y, z in points
        for yaw in YAWS
        if not reaches(cfg, x, y, z, yaw)
    ]


def wrapped(a: float) -> float:
    return math.remainder(a, 2.0 * math.pi)


def solve_table(
    x: float,
    y: float,
    z: float,
    yaw: float,
    base: BasePose,
    pitch: float = math.pi,
    yaw_offset: float = 0.0,
    model: Model = KATANA_6M180,
) -> Joints | None:
    """IK for a table pose (metres, gripper yaw) as `KatanaArm` sends it (`table_to_arm`)."""
    return ik(table_to_arm(x, y, z, yaw, base, pitch, yaw_offset), model)


# --- the adapter's frame through the port ---------------------------------------------------


def test_top_down_ik_keeps_the_yaw_and_round_trips_through_the_table_frame():
    base = BasePose(0.03, -0.25, 0.3815, 0.0)
    rng = np.random.default_rng(1)
    solved = 0
    for x, y, z, yaw in rng.uniform((-0.15, -0.09, 0.01, -1.0), (0.21, 0.01, 0.18, 1.0), (300, 4)):
        q = solve_table(x, y, z, yaw, base)
        if q is None:
            continue
        solved += 1
        for s in ik_solutions(table_to_arm(x, y, z, yaw, base)):
            back = arm_to_table(*dk(s), base)
            assert back[:3] == pytest.approx((x, y, z), abs=1e-9)
            assert wrapped(back[3] - yaw) == pytest.approx(0.0, abs=1e-6)
    assert solved > 150


# --- the configured rig ---------------------------------------------------------------------


def test_the_workspace_box_and_park_pose_are_reachable_reaches():
    cfg = config()
    ws = cfg.workspace
    corners = list(itertools.product(ws.x, ws.y, ws.z))
    assert len(corners) == 8 and unreached(cfg, corners) == []
    grid = itertools.product(np.linspace(*ws.x, 7), np.linspace(*ws.y, 7), np.linspace(*ws.z, 5))
    assert unreached(cfg, grid) == []
    px, py, pz, pyaw = cfg.park
    assert reaches(cfg, px, py, pz, pyaw)
    assert solve_table(px, py, pz, pyaw, cfg.base, cfg.pitch, cfg.yaw_offset) is not None


def test_the_workspace_box_has_a_margin():
    """The box grown by 1 cm on every side is still reachable."""
    cfg = config()
    (x0, x1), (y0, y1), (z0, z1) = cfg.workspace.x, cfg.workspace.y, cfg.workspace.z
    grown = itertools.product(
        np.linspace(x0 - 0.01, x1 + 0.01, 9),
        np.linspace(y0 - 0.01, y1 + 0.01, 7),
        np.linspace(max(z0 - 0.01, 0.0), z1 + 0.01, 5),
    )
    assert unreached(cfg, grown) == []


def test_the_box_holds_the_play_area_and_the_park_pose_is_at_its_near_edge():
    cfg = config()
    ws = cfg.workspace
    assert ws.x[0] <= -PLAY_X and ws.x[1] >= PLAY_X
    assert ws.y[0] <= -PLAY_Y and ws.y[1] >= PLAY_Y
    assert ws.z[0] <= GRASP_Z and ws.z[1] >= MotorConfig().travel_height
    assert cfg.base.z == pytest.approx(katana.BASE_HEIGHT)  # standing on the table
    assert cfg.base.y < ws.y[0]  # the arm stands outside the box
    px, py, pz, _ = cfg.park
    assert ws.contains(px, py, pz)
    assert (py, pz) == (ws.y[0], ws.z[1])  # nearest the arm, at the top


def test_yaw_plus_pi_reaches_what_yaw_cannot():
    """At the box's centre the gripper yaw 0 needs motor 5 inside its 24-degree dead band
    (found by scanning the box); the symmetric yaw pi does not. `KatanaArm` retries it."""
    cfg = config()
    x, y, z, yaw = 0.0, 0.0, 0.06, 0.0
    assert cfg.workspace.contains(x, y, z)
    pose = table_to_arm(x, y, z, yaw, cfg.base, cfg.pitch, cfg.yaw_offset)
    assert not reachable(pose)
    assert reachable(table_to_arm(x, y, z, yaw + math.pi, cfg.base, cfg.pitch, cfg.yaw_offset))
    free_wrist = Limits((*LIMITS.offset[:4], 0.0), (*LIMITS.stop[:4], 2 * math.pi))
    assert reachable(pose, Model(limits=free_wrist))  # only motor 5's range is in the way


# --- what no configuration can do ------------------------------------------------------------


def test_no_base_pose_reaches_the_whole_play_area_reaches():
    """Top-down at grasp and at travel height alike, the 6M180 reaches a ring less than
    0.20 m wide (the elbow folds 127 degrees at most, upper arm and forearm stretch to 329
    mm) for any shoulder height from 0.10 to 0.60 m; from a base outside the play area its
    farthest point is at least its 0.20 m depth farther than its nearest."""
    base = BasePose(0.0, 0.0, 0.0, 0.0)
    radii = np.arange(0.0, 0.405, 0.01)
    for height in np.arange(0.10, 0.61, 0.025):  # the shoulder above the table
        ring = [
            all(
                any(
                    reachable(table_to_arm(0.0, r, z - height, yaw, base))
                    for yaw in (0.0, math.pi / 2, math.pi, 3 * math.pi / 2)
                )
                for z in (GRASP_Z, TRAVEL_Z)
            )
            for r in radii
        ]
        # a reachable interval 0.20 m long would hold 20 consecutive radii of this grid
        widest = max((len(list(run)) for ok, run in itertools.groupby(ring) if ok), default=0)
        assert widest * 0.01 < 0.20, height
    corners = np.array(list(itertools.product((-PLAY_X, PLAY_X), (-PLAY_Y, PLAY_Y))))
    for bx, by in itertools.product(np.linspace(-0.6, 0.6, 49), repeat=2):
        if abs(bx) <= PLAY_X and abs(by) <= PLAY_Y:
            continue
        nearest = math.hypot(max(abs(bx) - PLAY_X, 0.0), max(abs(by) - PLAY_Y, 0.0))
        farthest = np.hypot(*(corners - (bx, by)).T).max()
        assert farthest - nearest >= 2 * PLAY_Y - 1e-9


def test_standing_on_the_table_the_travel_height_ends_022_m_out():
    """Why the config tilts the gripper: straight down, with the shoulder 0.2015 m above the
    table, the travel height ends 0.22 m out, and the grasp height starts 0.105 m out."""
    base = BasePose(0.0, 0.0, katana.BASE_HEIGHT, 0.0)
    yaws = np.linspace(0.0, 2 * math.pi, 8, endpoint=False)
    for r, expected in ((0.20, True), (0.22, True), (0.23, False), (0.28, False)):
        assert any(reachable(table_to_arm(0.0, r, 0.12, yaw, base)) for yaw in yaws) == expected
    for r, expected in ((0.10, False), (0.11, True)):
        assert any(reachable(table_to_arm(0.0, r, GRASP_Z, yaw, base)) for yaw in yaws) == expected


def test_the_old_defaults_reach_nothing():
    """Issue case 4: with `KatanaConfig()` (base at the table origin, the stand-in's box)
    no sampled top-down target has an IK solution, and the park pose has none either."""
    cfg = KatanaConfig()
    assert cfg.base == BasePose()
    ws = cfg.workspace
    rng = np.random.default_rng(4)
    low, high = (ws.x[0], ws.y[0], ws.z[0], -math.pi / 4), (ws.x[1], ws.y[1], ws.z[1], math.pi / 4)
    targets = rng.uniform(low, high, (500, 4))
    assert sum(reaches(cfg, *t) for t in targets) == 0
    assert not reaches(cfg, *cfg.park)


def test_the_adapters_atan1_is_knis():
    """`table_to_arm` sends phi = atan1(X, Y) + pi/2 as KNI's IK imposes it; both agree,
    at the origin (0) and on the axes included."""
    from jaxcur.robot.backends.katana import _kni_atan1

    rng = np.random.default_rng(5)
    points = [(0.0, 0.0), (0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0)]
    points += [tuple(p) for p in rng.normal(size=(200, 2))]
    for x, y in points:
        assert _kni_atan1(x, y) == katana.atan1(x, y)
