# The MuJoCo stand-in (jaxcur.robot.backends.sim): table, four 25 mm cubes, overhead camera.
# Any key of jaxcur.robot.backends.sim.SimConfig may be set here or as robot.<key>=...
# (e.g. placement_noise, image_noise, light_jitter, settle_time); the defaults are its.
kind: sim
