"""MuJoCo models of the two arms, built from primitives (capsules, boxes, cylinders) on the
published joint frames, with position servos and two fingers that hold a block by friction.

`so101()` and `katana()` return an `ArmModel`: XML fragments for a scene's `<worldbody>`,
`<tendon>`, `<equality>` and `<actuator>`, and the names a driver needs. Each arm's joint
angles are those of its kinematics module: qpos of `joints` is `so101.Joints` (the
published MJCF's radians) or `katana.Joints` (KNI's motor angles, through each hinge's
`ref`), and the site `grasp` is its grasp point, so `so101.forward` and `katana.dk` predict
where MuJoCo puts it (tests/robot/kinematics/test_arm_mjcf.py). The actuators come in joint
order, then `gripper`, whose ctrl is the gap between the fingers in metres (0 closes them).
`scene()` wraps an arm in a minimal world (the stand-in's solver settings, a floor at z = 0,
a 25 mm cube) for `mujoco.MjModel.from_xml_string`.

The grasp site's frame is the stand-in gripper's (`jaxcur.robot.geometry`): z from the
fingertips towards the wrist, x the fingers' closing axis; the finger pads have the stand-in's
size (`FINGER`) and height above the grasp point (`FINGER_Z`). Both published grippers have
one hinged jaw; here two slide fingers, coupled, close symmetrically on the grasp point.

Servos. A saturated DC servo is a torque source with the viscous drag of its back-EMF: the
torque falls linearly from stall at rest to zero at the no-load speed. Each joint is so
modelled: a position actuator (`kp`, `kv`) clamped at the stall torque, and joint damping of
stall torque over no-load speed, which caps a saturated joint's speed at the no-load speed.

* SO-101, every joint an STS3215 (the `sts3215` class of TheRobotStudio/SO-ARM100
  Simulation/SO101/joints_properties.xml and google-deepmind/mujoco_menagerie
  robotstudio_so101/so101.xml): damping 0.60, frictionloss 0.052, armature 0.028; kp 998.22,
  kv 2.731, force +-2.94 N m (menagerie, derived for LeRobot's P_Coefficient 16 after
  Gregory119/RBE501-RL-arm-project gymnasium_env/README.md). 2.94 N m is the STS3215's 30 kg cm
  stall torque and the published damping its stall torque over its 45 rpm no-load speed
  (gymnasium_env/calc_actuator_model.py: 2.94 / 4.71 = 0.62): saturated, a joint turns at
  most 4.8 rad/s. The gripper servo runs at half torque (huggingface/lerobot
  src/lerobot/robots/so101_follower/so101_follower.py writes Max_Torque_Limit 500 of 1000),
  seen through the jaw's 0.0789 m lever (menagerie's moving-jaw tip sphere from its hinge):
  18.6 N per finger. Link masses: the published bodies' (so101_new_calib.xml inertials).
* Katana 6M180 (uos/katana_driver katana_description/urdf/katana_400_6m180.urdf.xacro): link
  masses and velocity limits (180 encoder counts per 10 ms, the Katana's top speed) are the
  URDF's. Its efforts (0.01 to 1.5 N m, what its Gazebo controller used) cannot hold the
  links and no motor rating is in the sources, so each pitch motor gets twice the torque that
  holds what lies beyond it stretched out horizontally (`_katana_forces`: 14.8, 6.5, 2.5 N m),
  motor 1 motor 2's and motor 5 motor 4's; kp saturates at the SO-101's error (2.94 / 998.22
  = 2.9 mrad), kv damps critically (MuJoCo's `dampratio` 1), and each motor, the fingers'
  too, carries the STS3215's armature for want of the Katana's. The bodies are
  gravity-compensated (`gravcomp`), standing in for the Katana's controllers, which hold a
  pose; the SO-101's servos hold theirs with their P gain alone (LeRobot sets I_Coefficient
  0), sagging a fraction of a milliradian. Fingers: the URDF's 0.5 N m and 0.718834 rad/s
  through a 0.0842 m lever (finger hinge 0.0663 m, tool 0.1505 m past motor 5): 5.9 N each.

Contacts: arm geoms collide with the world and the blocks, not with one another; the pads
(priority 1) have `condim` 4 (torsional friction, so a held cube does not spin) and friction
1.0 against the blocks' 0.6.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from jaxcur.robot.geometry import BLOCK_SIZE, FINGER, FINGER_X, FINGER_Z
from jaxcur.robot.kinematics import katana as katana_kinematics
from jaxcur.robot.kinematics import so101 as so101_kinematics

GAP_MAX = 0.04  # m, the fingers' widest gap: a 25 mm block with 7.5 mm to spare each side
GRASP_SITE = "grasp"
FINGER_JOINTS = ("finger_left", "finger_right")
_ARM = 'contype="2" conaffinity="1"'  # touches the world and blocks, not the arm itself
_PAD = 'condim="4" friction="1 0.005 0.0001" priority="1"'
# m, the palm's half sizes, just above the pads. Along the closing axis it reaches 2 mm
# beyond the stand-in's ideal fingers (`geometry.FINGER_X`), as far as the pads opened 3 mm
# each side of a block: where the safety monitor clears the fingers' way, the palm's is
# clear too (a palm wider than the open fingers would come down on a neighbouring tower the
# fingers clear). Fingers opened wider stick out beyond it.
_PALM = (FINGER_X + FINGER[0] + 0.002, 0.012, 0.01)
_PALM_TOP = FINGER_Z + FINGER[2] + 0.002 + 2 * _PALM[2]  # m above the grasp point: 2 mm
# above the pads, the palm's bottom clears a held cube's top by 9.5 mm
_SATURATION = 2.94 / 998.22  # rad: the SO-101 servo's error at which its torque saturates


class ArmModel(NamedTuple):
    """An arm's MJCF fragments and the names that drive it."""

    name: str  # the model's name
    body: str  # the body tree, for <worldbody>
    tendon: str  # for <tendon>: the fingers' gap
    equality: str  # for <equality>: the fingers move together
    actuator: str  # for <actuator>: one per joint, then the gripper
    joints: tuple[str, ...]  # the arm's hinges, base to wrist: qpos order
    actuators: tuple[str, ...]  # `joints`' position servos in order, then "gripper"


class Servo(NamedTuple):
    """A joint's motor: a position actuator clamped at `force`, on a damped joint."""

    kp: float  # N m/rad (N/m for the fingers' gap)
    force: float  # N m, the stall torque: the actuator's clamp
    damping: float  # N m s/rad, the back-EMF's drag: stall torque over no-load speed
    kv: float | None = None  # N m s/rad; None: critical damping (MuJoCo's dampratio 1)
    armature: float = 0.0  # kg m^2, the rotor's inertia through the gears
    frictionloss: float = 0.0  # N m


class Gripper(NamedTuple):
    """The servo that drives the fingers, and the lever from its axis to the fingertips."""

    servo: Servo
    lever: float  # m


def _vec(v: tuple[float, ...]) -> str:
    return " ".join(f"{x:.10g}" for x in v)


def _joint(name: str, kind: str, axis: str, lo: float, hi: float, servo: Servo, ref: float) -> str:
    return (
        f'<joint name="{name}" type="{kind}" axis="{axis}" range="{lo:.10g} {hi:.10g}" '
        f'ref="{ref:.10g}" damping="{servo.damping:.10g}" '
        f'armature="{servo.armature:.10g}" frictionloss="{servo.frictionloss:.10g}"/>'
    )


def _actuator(name: str, target: str, lo: float, hi: float, servo: Servo) -> str:
    gain = f'kv="{servo.kv:.10g}"' if servo.kv is not None else 'dampratio="1"'
    return (
        f'<position name="{name}" {target} kp="{servo.kp:.10g}" {gain} '
        f'forcerange="{-servo.force:.10g} {servo.force:.10g}" ctrlrange="{lo:.10g} {hi:.10g}"/>'
    )


def _gripper(gripper: Gripper, mass: float, gravcomp: float) -> tuple[str, str, str, str]:
    """The grasp site, palm and fingers (for the tool body), and the tendon, equality and
    actuator that close them: the servo seen at its fingertip, shared by the two fingers."""
    servo, lever = gripper
    # The servo, seen at the jaw's tip, drives the gap (the two slides' sum): the gap gets its
    # kp, kv and force through the lever. Each slide moves half as fast as the gap, so it
    # carries twice the gap's damping and armature, and the whole of its friction.
    finger = Servo(
        kp=servo.kp / lever**2,
        force=servo.force / lever,
        damping=2.0 * servo.damping / lever**2,
        kv=None if servo.kv is None else servo.kv / lever**2,
        armature=2.0 * servo.armature / lever**2,
        frictionloss=servo.frictionloss / lever,
    )
    palm_z = _PALM_TOP - _PALM[2]
    fingers = "".join(
        f'<body name="{name}" gravcomp="{gravcomp}">'
        f"{_joint(name, 'slide', _vec((side, 0, 0)), 0.0, GAP_MAX / 2, finger, 0.0)}"
        f'<geom name="{name}_pad" type="box" size="{_vec(FINGER)}" '
        f'pos="{_vec((side * FINGER[0], 0.0, FINGER_Z))}" mass="{mass / 2:.10g}" {_ARM} {_PAD}/>'
        "</body>"
        for name, side in zip(FINGER_JOINTS, (-1.0, 1.0), strict=True)
    )
    body = (
        f'<site name="{GRASP_SITE}" size="0.003"/>'
        f'<geom name="palm" type="box" size="{_vec(_PALM)}" pos="0 0 {palm_z:.10g}" '
        f'mass="0" {_ARM}/>{fingers}'
    )
    left, right = FINGER_JOINTS
    slides = "".join(f'<joint joint="{name}" coef="1"/>' for name in FINGER_JOINTS)
    tendon = f'<fixed name="gap">{slides}</fixed>'
    equality = f'<joint joint1="{left}" joint2="{right}" polycoef="0 1 0 0 0"/>'
    actuator = _actuator("gripper", 'tendon="gap"', 0.0, GAP_MAX, finger)
    return body, tendon, equality, actuator


def _placed(pos: tuple[float, float, float], yaw: float) -> str:
    return f'pos="{_vec(pos)}" quat="{_vec((math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)))}"'


# --- SO-101 ---------------------------------------------------------------------------------

SO101_SERVO = Servo(
    kp=998.22, force=2.94, damping=0.60, kv=2.731, armature=0.028, frictionloss=0.052
)
SO101_GRIPPER = Gripper(SO101_SERVO._replace(force=2.94 / 2), lever=0.0789)
SO101_MASSES = (0.100006, 0.103, 0.104, 0.079, 0.087)  # kg: shoulder ... gripper bodies
SO101_JAW_MASS = 0.012  # kg, the moving jaw
_SO101_RADIUS = 0.016  # m, the links' capsules


def so101(pos: tuple[float, float, float] = (0.0, 0.0, 0.0), yaw: float = 0.0) -> ArmModel:
    """The SO-101 with its base frame at `pos` (metres), turned by `yaw` about z.

    Bodies and joints are the published model's (`so101.FRAMES`, `so101.LIMITS`); each
    body's capsule runs from its joint to the next body's.
    """
    tool, tendon, equality, actuator = _gripper(SO101_GRIPPER, SO101_JAW_MASS, 0.0)
    children = [f.pos for f in so101_kinematics.FRAMES[1:]]
    children.append((0.0, 0.0, _PALM_TOP + _SO101_RADIUS - so101_kinematics.FINGERTIP))
    limits = so101_kinematics.LIMITS
    opened = [
        f'<body name="{frame.name}" pos="{_vec(frame.pos)}" quat="{_vec(frame.quat)}">'
        f"{_joint(name, 'hinge', '0 0 1', lo, hi, SO101_SERVO, 0.0)}"
        f'<geom type="capsule" fromto="0 0 0 {_vec(child)}" size="{_SO101_RADIUS}" '
        f'mass="{mass:.10g}" {_ARM}/>'
        for frame, child, mass, name, lo, hi in zip(
            so101_kinematics.FRAMES,
            children,
            SO101_MASSES,
            so101_kinematics.JOINTS,
            limits.lower,
            limits.upper,
            strict=True,
        )
    ]
    tool_body = f'<body name="tool" pos="0 0 {-so101_kinematics.FINGERTIP:.10g}">{tool}</body>'
    pan_x, pan_y = so101_kinematics.PAN_AXIS
    base = (
        f'<body name="base" {_placed(pos, yaw)}>'
        f'<geom type="cylinder" size="0.045 0.025" pos="{pan_x:.10g} {pan_y:.10g} 0.025" {_ARM}/>'
    )
    body = base + "".join(opened) + tool_body + "</body>" * (len(opened) + 1)
    actuators = "".join(
        _actuator(name, f'joint="{name}"', lo, hi, SO101_SERVO)
        for name, lo, hi in zip(so101_kinematics.JOINTS, limits.lower, limits.upper, strict=True)
    )
    return ArmModel(
        name="so101",
        body=body,
        tendon=tendon,
        equality=equality,
        actuator=actuators + actuator,
        joints=so101_kinematics.JOINTS,
        actuators=(*so101_kinematics.JOINTS, "gripper"),
    )


# --- Katana 6M180 ---------------------------------------------------------------------------

KATANA_JOINTS = ("motor1_pan", "motor2_lift", "motor3_lift", "motor4_lift", "motor5_wrist_roll")
KATANA_SPEED = (2.208932, 1.190799, 1.190799, 2.208932, 2.208932)  # rad/s, the URDF's
KATANA_MASSES = (0.74793301875, 0.80174941875, 0.79241664375, 0.69149323125, 0.25622555625)
KATANA_GRIPPER_MASS = 0.0552136183596  # kg, katana_gripper_link (fixed to motor 5's link)
KATANA_FINGER_MASS = 0.0251722230462  # kg, each finger
KATANA_ARMATURE = 0.028  # kg m^2, a geared servo's rotor: the SO-101's STS3215, for want of one
KATANA_GRIPPER = Gripper(
    Servo(kp=0.5 / _SATURATION, force=0.5, damping=0.5 / 0.718834, armature=KATANA_ARMATURE),
    lever=0.0842,
)
KATANA_WRIST = 0.1523  # m, motor 4's axis to motor 5's link (URDF link4_length)
KATANA_TOOL = 0.1505  # m, motor 5's link to the tool frame (URDF link5_length)
# KNI's angles of the drawn pose (every link straight up, the tool x axis along the arm's y
# axis at motor 1 = 0) and each hinge's axis: `katana.dk` turns links by these differences
_KATANA_REF = (0.0, math.pi / 2, math.pi, math.pi, 0.0)
_KATANA_AXES = ("0 0 1", "0 1 0", "0 1 0", "0 -1 0", "0 0 -1")
_KATANA_RADIUS = 0.025  # m, the links' capsules
_GRAVITY = 9.81  # m/s^2


def _katana_forces(lengths: tuple[float, ...], masses: tuple[float, ...]) -> tuple[float, ...]:
    """Twice the torque each pitch motor needs to hold what lies beyond it stretched out
    horizontally (each link's mass at its capsule's middle, the fingers at the tool point);
    motor 1 gets motor 2's, motor 5 motor 4's.

    Args:
        lengths: motor 2's to motor 5's links, m (the last to the palm).
        masses: motor 2's to motor 5's links, kg.
    """
    starts = [sum(lengths[:k]) for k in range(len(lengths))]
    parts = [(m, a + length / 2) for m, a, length in zip(masses, starts, lengths, strict=True)]
    parts.append((2 * KATANA_FINGER_MASS, starts[3] + KATANA_TOOL))
    hold = [_GRAVITY * sum(m * (r - a) for m, r in parts if r > a) for a in starts[:3]]
    return 2 * hold[0], 2 * hold[0], 2 * hold[1], 2 * hold[2], 2 * hold[2]


def katana(pos: tuple[float, float, float] = (0.0, 0.0, 0.0), yaw: float = 0.0) -> ArmModel:
    """The Katana 6M180 with its base plate's underside at `pos` (metres), turned by `yaw`
    about z: KNI's origin is `katana.BASE_HEIGHT` above it.

    Segment lengths are `katana.LENGTHS` (motor 5's link split as the URDF splits it),
    ranges `katana.LIMITS`.
    """
    model = katana_kinematics.KATANA_6M180
    upper, fore = (length / 1000.0 for length in model.lengths[:2])
    palm_top = KATANA_TOOL - (_PALM_TOP + _KATANA_RADIUS)  # motor 5's capsule ends on the palm
    base_height = katana_kinematics.BASE_HEIGHT
    lows = [min(o, s) for o, s in zip(model.limits.offset, model.limits.stop, strict=True)]
    highs = [max(o, s) for o, s in zip(model.limits.offset, model.limits.stop, strict=True)]
    masses = (*KATANA_MASSES[:4], KATANA_MASSES[4] + KATANA_GRIPPER_MASS)
    forces = _katana_forces((upper, fore, KATANA_WRIST, palm_top), masses[1:])
    servos = [
        Servo(kp=f / _SATURATION, force=f, damping=f / v, armature=KATANA_ARMATURE)
        for f, v in zip(forces, KATANA_SPEED, strict=True)
    ]
    tool, tendon, equality, actuator = _gripper(KATANA_GRIPPER, 2 * KATANA_FINGER_MASS, 1.0)
    # (body position in its parent, its quaternion, its capsule's ends)
    links = (
        ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.1, 0.0, 0.0, base_height)),
        ((0.0, 0.0, base_height), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0, upper)),
        ((0.0, 0.0, upper), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0, fore)),
        ((0.0, 0.0, fore), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0, KATANA_WRIST)),
        ((0.0, 0.0, KATANA_WRIST), (1.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0, 0.0, palm_top)),
    )
    opened = [
        f'<body name="{name}_link" pos="{_vec(at)}" quat="{_vec(quat)}" gravcomp="1">'
        f"{_joint(name, 'hinge', axis, lo, hi, servo, ref)}"
        f'<geom type="capsule" fromto="{_vec(ends)}" size="{_KATANA_RADIUS}" '
        f'mass="{mass:.10g}" {_ARM}/>'
        for (at, quat, ends), name, axis, lo, hi, servo, ref, mass in zip(
            links,
            KATANA_JOINTS,
            _KATANA_AXES,
            lows,
            highs,
            servos,
            _KATANA_REF,
            masses,
            strict=True,
        )
    ]
    tool_body = (
        f'<body name="tool" pos="0 0 {KATANA_TOOL:.10g}" quat="0 1 0 0" gravcomp="1">{tool}</body>'
    )
    base = (
        f'<body name="katana_base" {_placed(pos, yaw)}>'
        f'<geom type="cylinder" size="0.06 0.05" pos="0 0 0.05" {_ARM}/>'
    )
    body = base + "".join(opened) + tool_body + "</body>" * (len(opened) + 1)
    actuators = "".join(
        _actuator(name, f'joint="{name}"', lo, hi, servo)
        for name, lo, hi, servo in zip(KATANA_JOINTS, lows, highs, servos, strict=True)
    )
    return ArmModel(
        name="katana_6m180",
        body=body,
        tendon=tendon,
        equality=equality,
        actuator=actuators + actuator,
        joints=KATANA_JOINTS,
        actuators=(*KATANA_JOINTS, "gripper"),
    )


# --- a world to load an arm in ----------------------------------------------------------------


def physics(timestep: float = 0.001) -> str:
    """The stand-in's solver settings and contact defaults, as MJCF (`<option>` and
    `<default>`), for every scene: `scene()` here and `jaxcur.robot.backends.sim`'s.

    A `timestep` step (1 ms by default), the implicit-fast integrator, elliptic friction cones
    with `impratio` 10, stiff contacts (`solref` 4 ms, `solimp` 0.95-0.99) and friction 0.6;
    docs/robot.md ("Physics settings") says what they were chosen for.
    """
    return (
        f'<option timestep="{timestep}" integrator="implicitfast" cone="elliptic" '
        'impratio="10"/>\n  <default><geom solref="0.004 1" solimp="0.95 0.99 0.001" '
        'friction="0.6 0.005 0.0001"/></default>'
    )


def scene(arm: ArmModel, cube: tuple[float, float, float] | None = None) -> str:
    """A whole MJCF document: `arm`, a floor at z = 0 and, centred at `cube` (metres), a free
    25 mm cube named "cube" as the stand-in's blocks are (10 g), under `physics()`."""
    half = BLOCK_SIZE / 2
    block = (
        ""
        if cube is None
        else f'<body name="cube" pos="{_vec(cube)}"><freejoint/>'
        f'<geom name="cube" type="box" size="{half} {half} {half}" mass="0.01"/></body>'
    )
    return f"""<mujoco model="{arm.name}">
  <compiler angle="radian" autolimits="true"/>
  {physics()}
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.01"/>
    {arm.body}
    {block}
  </worldbody>
  <tendon>{arm.tendon}</tendon>
  <equality>{arm.equality}</equality>
  <actuator>{arm.actuator}</actuator>
</mujoco>
"""
