# A real Katana arm (KNI's C interface) and an OpenCV camera. See README "Robot".
kind: katana
calibration: ???         # path to calibration.json (jaxcur.robot.calibration.calibrate)
camera:
  source: 0              # cv2.VideoCapture device index, or a video file path
  warmup: 20             # frames dropped while auto-exposure settles
katana:                  # jaxcur.robot.katana.KatanaConfig
  library: libkni_wrapper.so
  config_file: katana6M180.cfg
  ip_address: 192.168.1.1
