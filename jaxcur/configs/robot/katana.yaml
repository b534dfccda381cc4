# A real Katana arm (KNI's C interface) and an OpenCV camera. See docs/robot.md, "Connecting a real Katana and camera".
# camera: jaxcur.robot.backends.opencv_camera.CameraConfig (source, warmup);
# katana: jaxcur.robot.backends.katana.KatanaConfig (library, config_file, ip_address, ...).
# The pose, box, pitch and park pose below are for a Katana 6M180 standing on the table 0.18 m
# behind the play area's centre; tests/robot/backends/test_katana_reach.py checks them with a port of
# KNI's IK (jaxcur/robot/kinematics/katana.py). Measure your own rig and set them to match it.
kind: katana
calibration: ???         # path to calibration.json (jaxcur.robot.pipeline.calibration.calibrate)
katana:
  # base: where KNI's origin sits in table metres. KNI's z = 0 is the shoulder axis, 0.2015 m
  # above the base plate (the katana_driver URDF's base_height), so an arm standing on the table
  # has z = 0.2015; on a riser, add its height (a z too low sends the gripper into the table).
  base: {x: 0.0, y: -0.18, z: 0.2015, yaw: 0.0}
  # pitch: the gripper tilted 17 degrees from the vertical (pi is straight down), radially away
  # from the arm. Straight down the 6M180 reaches only a ring about 0.12 m wide at grasp and
  # travel height together, less than the play area's 0.20 m depth; tilted it reaches all of it.
  # KNI's IK checks only the position, so it may tilt the gripper 17 degrees towards the arm
  # instead: the same point and the same finger axis.
  pitch: 2.85
  # workspace: the play area (|x| <= 0.14, |y| <= 0.10) from just under a floor block's centre
  # up to the travel height (motor.travel_height, 0.12); the box grown by 1 cm on every side is
  # still reachable for every yaw the loop sends (or yaw + pi, which the adapter retries).
  workspace: {x: [-0.14, 0.14], y: [-0.10, 0.10], z: [0.01, 0.12]}
  # park: the box's edge nearest the arm, at its top: the arm reaches no farther out of the
  # camera's view at that height.
  park: [0.0, -0.10, 0.12, 0.0]
  # the gripper encoders of your .cfg's [GRIPPER] section (katana6M180: 30770 / 12240, the
  # values kni_wrapper.cpp's setGripper hard-codes; the Katana 300's .cfg: 31000 / -16768).
  # connect() closes the empty gripper once and refuses the arm unless it reaches them.
  gripper_open_encoder: 30770
  gripper_closed_encoder: 12240
