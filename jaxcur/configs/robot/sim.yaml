# The MuJoCo stand-in (jaxcur.robot.sim): table, four 25 mm cubes, overhead camera.
kind: sim
placement_noise: 0.0015  # m, std of the gripper's xy error when placing
image_noise: 0.0         # grey levels, std of Gaussian pixel noise
light_jitter: 0.0        # relative spread of the light's intensity per frame
settle_time: 1.0         # s simulated after each release
