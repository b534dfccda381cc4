# The MuJoCo stand-in (jaxcur.robot.backends.sim): table, four 25 mm cubes, overhead camera.
# Any key of jaxcur.robot.backends.sim.SimConfig may be set here or as robot.<key>=...
# (e.g. placement_noise, image_noise, light_jitter, settle_time); the defaults are its.
# arm: ideal (the default: a mocap gripper with a weld), katana or so101 (the real arm's MJCF,
# driven through its servos; its own play area and workspace unless given), e.g. robot.arm=so101.
kind: sim
