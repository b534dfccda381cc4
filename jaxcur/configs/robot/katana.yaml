# A real Katana arm (KNI's C interface) and an OpenCV camera. See docs/robot.md, "Connecting a real Katana and camera".
# camera: jaxcur.robot.backends.opencv_camera.CameraConfig (source, warmup);
# katana: jaxcur.robot.backends.katana.KatanaConfig (library, config_file, ip_address, ...).
kind: katana
calibration: ???         # path to calibration.json (jaxcur.robot.pipeline.calibration.calibrate)
