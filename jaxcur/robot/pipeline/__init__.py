"""The paper's pipeline (§III-A, §III-B): perception, memory, attention, motor, the safety
monitor and the teacher, and the camera's calibration. Backend-free: no MuJoCo here."""
