# @package _global_
# An SO-101 arm (six Feetech STS3215 servos on one serial bus) and an OpenCV camera. See
# docs/robot.md, "Connecting an SO-101". This file is placed at the config's top level
# (`@package _global_`) because the SO-101's reach sets the play area as well as the arm:
# robot.* is the rig, play_area the floor it can place on.
# camera: jaxcur.robot.backends.opencv_camera.CameraConfig (source, warmup);
# so101: jaxcur.robot.backends.so101.SO101Config (port, calibration, base, workspace, ...).
# The pose, box and park pose below are checked by tests/robot/backends/test_so101.py
# against the SO-101's kinematics (jaxcur/robot/kinematics/so101.py) and are its defaults.
# Measure your own rig and set them to match it.
robot:
  kind: so101
  calibration: ???       # path to calibration.json (jaxcur.robot.pipeline.calibration.calibrate)
  so101:
    port: /dev/ttyACM0   # the bus adapter (ls /dev/ttyACM* /dev/ttyUSB*)
    calibration: ???     # the file of lerobot-calibrate: ~/.cache/huggingface/lerobot/calibration/robots/so101_follower/NAME.json
    # base: where the arm's base frame (its base plate, under the pan axis' back) sits in table
    # metres, facing +y. Straight down the SO-101 reaches nothing above 0.09 m over its base
    # plate, and play travels at 0.12 m (motor.travel_height): the arm stands on a 7 cm riser,
    # which must not reach more than 5 cm in front of the pan axis (the gripper works below
    # its top). Its pan axis is 0.157 m behind the play area's centre (0.0388 m ahead of the
    # base frame's origin).
    base: {x: 0.0, y: -0.1958353, z: 0.07, yaw: 1.5707963267948966}
    # workspace: what it reaches top-down at every yaw from the floor to the travel height: a
    # ring 0.085-0.2475 m round the pan axis at these heights; this box lies inside it with
    # 5 mm to spare on every side.
    workspace: {x: [-0.09, 0.09], y: [-0.06, 0.06], z: [0.01, 0.12]}
    # park: the box's edge nearest the arm, at its top.
    park: [0.0, -0.06, 0.12, 0.0]
# floor placements only where the arm reaches (the stand-in's play area is 0.14 x 0.10), 1 cm
# inside the workspace box, as the stand-in's arms have theirs: a block placed at its edge,
# off by the arm's error, can still be picked up
play_area: [0.08, 0.05]
