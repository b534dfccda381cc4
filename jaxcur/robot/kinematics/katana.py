"""The Katana 6M180's kinematics as KNI 4.3 computes them, in plain Python.

A line-by-line port of KNI 4.3.0's analytical `KNI::KatanaKinematics6M180` (`DK`, `IK`,
`IK_b1b2costh3_6M180`, `thetacomp`, `PositionTest6M180`, `angledef`, `AnglePositionTest`;
src/InvKin/KatanaKinematics6M180.cpp) and of the helpers it uses from
include/common/MathHelperFunctions.h (`atan0`, `atan1`, `anglereduce`,
`findFirstEqualAngle`). KNI 4.3.0 is vendored in uos/katana_driver under `kni/KNI_4.3.0/`;
the code index holds copies of these two files without naming their repository. Which
kinematics runs: `CKatana::create` (uos/katana_driver kni/KNI_4.3.0/src/Base/kmlExt.cpp)
sets `mKinematics = 0` for every Katana type but 450, and `CikBase::_initKinematics`
(kni/KNI_4.3.0/src/InvKin/ikBase.cpp) then builds `KatanaKinematics6M180` for modelName
"Katana6M180", with the segment lengths of the .cfg file's [ENDEFFECTOR] section and each
motor's angleOffset/angleRange (`angleStop = angleOffset + angleRange`,
`CMotBase::setInitialParameters`, kni/KNI_4.3.0/src/Base/kmlMotBase.cpp).

Joint angles are KNI's motor angles in radians (`enc2rad`), motors 1-5 (the gripper, motor
6, takes no part). A pose is KNI's `TPos`: X, Y, Z in mm in the arm base frame (z = 0 on
the shoulder axis) and Z-X-Z Euler angles phi, theta, psi in radians.

The numbers, and where they come from:

* Segment lengths 190, 139, 147.3 mm: the hard-coded "Katana6M180 with flange" data of
  KNI's kinematics library, `AnaGuess::Kinematics6M180::initialize`
  (KNI_4.3.0/lib/kinematics/AnalyticalGuess/src/kinematics6M180.cpp; an unattributed copy
  in the code index), which gives the last segment as 41.0 mm ("for anglegripper: 155.5").
  The 6M180's own .cfg file (KNI_4.3.0/configfiles400/katana6M180.cfg, which
  uos/katana_driver katana/launch/katana_400_6m180.launch loads) is not in the index, so its
  [ENDEFFECTOR] values could not be read. `LENGTHS` uses 155.5 mm, the gripper: the ROS
  driver's URDF puts the tool frame (the point "used in IK etc.") 152.3 + 150.5 = 302.8 mm
  past joint 4 (uos/katana_driver katana_description/urdf/katana_400_6m180.urdf.xacro:
  link4_length 0.1523, link5_length 0.1505; link2 0.19 and link3 0.139 agree with KNI),
  and 147.3 + 155.5 = 302.8 mm. Only the sum of the last two enters the kinematics. Were the
  .cfg's last segment the flange's 41 mm, KNI's tool point would sit 114.5 mm above the
  fingertips and every commanded height would come out 114.5 mm higher (the safe side).
* Joint ranges: `LIMITS` from the same URDF's joint limits, which its comment says were
  "calculated using the KNI's GetEncoderMinPos(), GetEncoderMaxPos()", turned into KNI
  angles the way uos/katana_driver katana/src/KNIConverter.cpp does (URDF = KNI - pi for
  motors 1, 3, 4, 5; motor 2 unshifted). Their lower ends equal AnaGuess's angleOffsets
  exactly; their ranges (339, 132, 245, 224, 336 degrees) are 5-8 degrees narrower than
  AnaGuess's (346, 140, 250, 230, 342; `ANAGUESS_LIMITS`), so they are the cautious choice.
* The shoulder height, 0.2015 m above the base plate's underside (KNI z = 0 is the
  shoulder axis): the URDF's base_height, from katana_base_link to "katana_base_frame ...
  the reference coordinate system of the arm (the KNI kinematics are specified in this
  frame)". `BASE_HEIGHT` is that in metres.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable

Joints = tuple[float, float, float, float, float]  # KNI motor angles 1-5, radians
Pose = tuple[float, float, float, float, float, float]  # X, Y, Z mm; phi, theta, psi rad

BASE_HEIGHT = 0.2015  # m, base plate underside to the shoulder axis (KNI z = 0)
LENGTHS = (190.0, 139.0, 147.3, 155.5)  # mm: upper arm, forearm, wrist, gripper
FLANGE_LENGTHS = (190.0, 139.0, 147.3, 41.0)  # AnaGuess's "Katana6M180 with flange"

_TOLERANCE = 0.001  # KatanaKinematics6M180::_tolerance (mm^2 in PositionTest6M180)
_SLACK = 0.0087  # the slack AnglePositionTest allows at motor 1's and motor 2's offset


@dataclasses.dataclass(frozen=True)
class Limits:
    """Each motor's KNI angleOffset and angleStop (radians), motors 1-5."""

    offset: Joints
    stop: Joints


def _urdf(lower: float, upper: float, shift: bool) -> tuple[float, float]:
    return (lower + math.pi, upper + math.pi) if shift else (upper, lower)


_URDF = [  # katana_400_6m180.urdf.xacro: katana_motor{1..5}_*_joint lower, upper
    _urdf(-3.025528, 2.891097, True),
    _urdf(-0.135228, 2.168572, False),  # motor 2 counts down from its offset
    _urdf(-2.221804, 2.054223, True),
    _urdf(-2.033309, 1.876133, True),
    _urdf(-2.993240, 2.870985, True),
]


def _joints(values: Iterable[float]) -> Joints:
    q1, q2, q3, q4, q5 = values
    return q1, q2, q3, q4, q5


LIMITS = Limits(offset=_joints(lo for lo, _ in _URDF), stop=_joints(hi for _, hi in _URDF))
ANAGUESS_LIMITS = Limits(  # AnaGuess::Kinematics6M180::initialize, mAngleOffset/mAngleStop
    offset=(0.116064, 2.168572, 0.919789, 1.108284, 0.148353),
    stop=(6.154904, -0.274889, 5.283112, 5.122541, 6.117379),
)


@dataclasses.dataclass(frozen=True)
class Model:
    """A Katana 6M180 as KNI's IK sees it: segment lengths (mm) and motor ranges."""

    lengths: tuple[float, float, float, float] = LENGTHS
    limits: Limits = LIMITS


KATANA_6M180 = Model()


# --- KNI_MHF (MathHelperFunctions.h) ------------------------------------------------------


def atan0(in1: float, in2: float) -> float:
    """KNI_MHF::atan0: atan(in2 / in1), pi/2 when in1 == 0."""
    return math.pi / 2.0 if in1 == 0.0 else math.atan(in2 / in1)


def atan1(in1: float, in2: float) -> float:
    """KNI_MHF::atan1: the angle of (in1, in2) in [0, 2 pi); 0 at the origin."""
    if in1 == 0.0:
        return 0.0 if in2 == 0.0 else math.pi - (-1.0 if in2 < 0.0 else 1.0) * math.pi / 2.0
    if in1 < 0.0:
        return math.atan(in2 / in1) + math.pi
    if in2 < 0.0:
        return math.atan(in2 / in1) + 2.0 * math.pi
    return math.atan(in2 / in1)


def anglereduce(a: float) -> float:
    """KNI_MHF::anglereduce: a modulo 2 pi, in [0, 2 pi)."""
    return a - math.floor(a / (2.0 * math.pi)) * 2.0 * math.pi


def find_first_equal_angle(cos_value: float, sin_value: float, tolerance: float) -> float:
    """KNI_MHF::findFirstEqualAngle: the angle with this cosine and sine (0 if none agree).

    Arguments are clamped to [-1, 1] (rounding can push a cosine just past 1, where C's
    acos gives NaN, no candidate matches and a release build returns 0).
    """
    c, s = max(-1.0, min(1.0, cos_value)), max(-1.0, min(1.0, sin_value))
    v1 = (math.acos(c), -math.acos(c))
    v2 = (math.asin(s), math.pi - math.asin(s))
    for a in v1:
        for b in v2:
            if abs(anglereduce(a) - anglereduce(b)) < tolerance:
                return a
    return 0.0


# --- KatanaKinematics6M180 ----------------------------------------------------------------


def dk(q: Joints, model: Model = KATANA_6M180) -> Pose:
    """KatanaKinematics6M180::DK: motor angles -> (X, Y, Z mm, phi, theta, psi)."""
    l0, l1, l2, l3 = model.lengths
    a0 = q[0]
    a1 = q[1] - math.pi / 2.0
    a2 = a1 + (q[2] - math.pi)
    a3 = a2 + (math.pi - q[3])
    a4 = -q[4]
    factor = l0 * math.sin(a1) + l1 * math.sin(a2) + (l2 + l3) * math.sin(a3)
    x = math.cos(a0) * factor
    y = math.sin(a0) * factor
    z = l0 * math.cos(a1) + l1 * math.cos(a2) + (l2 + l3) * math.cos(a3)
    phi = math.atan2(math.cos(a0) * math.sin(a3), -(math.sin(a0) * math.sin(a3)))
    theta = math.acos(math.cos(a3))
    psi = math.atan2(math.sin(a3) * math.sin(a4), math.sin(a3) * math.cos(a4))
    return x, y, z, phi, theta, psi


@dataclasses.dataclass
class _Calc:  # KatanaKinematics6M180's angles_calc
    theta1: float
    theta234: float
    theta5: float
    theta2: float = 0.0
    theta3: float = 0.0
    theta4: float = 0.0
    b1: float = 0.0
    b2: float = 0.0
    costh3: float = 0.0


def _b1b2costh3(a: _Calc, p: tuple[float, float, float], model: Model) -> None:
    l0, l1, l2, l3 = model.lengths
    d5 = l2 + l3
    a.b1 = p[0] * math.cos(a.theta1) + p[1] * math.sin(a.theta1) - d5 * math.sin(a.theta234)
    a.b2 = p[2] - d5 * math.cos(a.theta234)
    a.costh3 = -(a.b1**2 + a.b2**2 - l0**2 - l1**2) / (2.0 * l0 * l1)


def _position_test(a: _Calc, p: tuple[float, float, float], model: Model) -> bool:
    l0, l1, l2, l3 = model.lengths
    temp = (
        l0 * math.sin(a.theta2)
        + l1 * math.sin(a.theta2 + a.theta3)
        + (l2 + l3) * math.sin(a.theta234)
    )
    xm2, ym2 = math.cos(a.theta1) * temp, math.sin(a.theta1) * temp
    zm2 = (
        l0 * math.cos(a.theta2)
        + l1 * math.cos(a.theta2 + a.theta3)
        + (l2 + l3) * math.cos(a.theta234)
    )
    return (p[0] - xm2) ** 2 + (p[1] - ym2) ** 2 + (p[2] - zm2) ** 2 < _TOLERANCE


def _thetacomp(a: _Calc, p: tuple[float, float, float], model: Model) -> None:
    l0, l1 = model.lengths[:2]
    a.theta2 = -math.pi / 2.0 - (
        atan0(a.b1, a.b2) + atan0(l0 + l1 * math.cos(a.theta3), l1 * math.sin(a.theta3))
    )
    a.theta4 = a.theta234 - a.theta2 - a.theta3
    if not _position_test(a, p, model):  # atan0's pi ambiguity; KNI does not test again
        a.theta2 += math.pi
        a.theta4 = a.theta234 - a.theta2 - a.theta3


def _angledef(a: _Calc, limits: Limits) -> Joints | None:
    """KNI's angledef + AnglePositionTest: the motor angles, or None outside the ranges."""
    t1 = a.theta1
    t2 = anglereduce(a.theta2 + math.pi / 2.0)
    t3 = anglereduce(a.theta3 + math.pi)
    t4 = anglereduce(math.pi - a.theta4)
    t5 = anglereduce(a.theta5)
    off, stop = limits.offset, limits.stop
    if t1 > stop[0]:
        t1 -= 2.0 * math.pi
    if t2 > math.pi:
        t2 -= 2.0 * math.pi
    if t5 < off[4]:
        t5 += 2.0 * math.pi
    if t1 + _SLACK < off[0] or t1 > stop[0]:
        return None
    if t2 - _SLACK > off[1] or t2 < stop[1]:
        return None
    if not (off[2] <= t3 <= stop[2] and off[3] <= t4 <= stop[3] and off[4] <= t5 <= stop[4]):
        return None
    return t1, t2, t3, t4, t5


def ik_solutions(pose: Pose, model: Model = KATANA_6M180) -> list[Joints]:
    """KatanaKinematics6M180::IK's candidate set: every solution it keeps (maybe none).

    KNI throws NoSolutionException (the C wrapper returns -1) exactly when this is empty;
    otherwise it moves to the candidate nearest the current encoders. As in KNI, phi is
    ignored (it is `atan1(X, Y) + pi/2`), and candidates are checked for position and the
    motor ranges only: for 0 < theta < pi the set also holds solutions whose tool tilts the
    mirrored way (their DK has phi + pi); at theta = pi (top-down) all share the pose.
    """
    x, y, z, _, theta, psi = pose
    p = (x, y, z)
    t1 = atan1(x, y)
    if t1 > math.pi:
        t1 -= math.pi
        if t1 > 179.91 / 180.0 * math.pi:
            t1 -= math.pi
    theta1 = (t1, t1 + math.pi)
    phi = atan1(x, y) + math.pi / 2.0
    r11 = math.cos(phi) * math.cos(psi) - math.sin(phi) * math.cos(theta) * math.sin(psi)
    r21 = math.sin(phi) * math.cos(psi) + math.cos(phi) * math.cos(theta) * math.sin(psi)
    r31 = math.sin(theta) * math.sin(psi)
    r32 = math.sin(theta) * math.cos(psi)

    theta5: list[float] = []  # per solution 0-7
    if theta in (0.0, math.pi):  # KNI's singular branches compare exactly, as here
        per_t1 = []
        for t in theta1:
            c1 = -math.sin(t)
            if theta == 0.0:
                c2 = -math.cos(t)
                cos5, sin5 = c1 * r11 - c2 * r21, c1 * r21 + c2 * r11
            else:
                c2 = math.cos(t)
                cos5, sin5 = c1 * r11 + c2 * r21, -c1 * r21 + c2 * r11
            per_t1.append(-find_first_equal_angle(cos5, sin5, _TOLERANCE))
        theta5 = [per_t1[i // 4] for i in range(8)]
    else:
        plus = -math.atan2(r31 / math.sin(theta), r32 / math.sin(theta))
        minus = -math.atan2(r31 / math.sin(-theta), r32 / math.sin(-theta))
        theta5 = [plus if i % 4 in (0, 1) else minus for i in range(8)]

    solutions: list[Joints] = []
    for i in range(8):
        a = _Calc(
            theta1=theta1[i // 4],
            theta234=theta if i % 4 in (0, 1) else -theta,
            theta5=theta5[i],
        )
        _b1b2costh3(a, p, model)
        if a.costh3**2 > 1.0:
            continue
        a.theta3 = math.acos(a.costh3) - math.pi if i % 2 == 0 else -math.acos(a.costh3) + math.pi
        _thetacomp(a, p, model)
        q = _angledef(a, model.limits)
        if q is not None:
            solutions.append(q)
    return solutions


def ik(pose: Pose, model: Model = KATANA_6M180, current: Joints | None = None) -> Joints | None:
    """One IK solution, None where KNI finds none (NoSolutionException).

    With `current`, the candidate nearest it (KNI takes the one nearest in encoders, which
    weighs the motors by their encoders per radian); without, the first candidate.
    """
    solutions = ik_solutions(pose, model)
    if not solutions:
        return None
    if current is None:
        return solutions[0]
    return min(solutions, key=lambda q: sum((a - b) ** 2 for a, b in zip(q, current, strict=True)))


def reachable(tpos: Pose, model: Model = KATANA_6M180) -> bool:
    """Whether KNI's IK has a solution for this `TPos` (moveToPos would not return -1)."""
    return bool(ik_solutions(tpos, model))
