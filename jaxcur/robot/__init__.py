"""The host side: the paper's robot loop (Fig. 2) around the pure core.

Every module talks to the hardware only through the two seams of `jaxcur.robot.seams`:
a `Camera` and an `Arm`. The MuJoCo stand-in (`jaxcur.robot.sim`) is the default backend.
"""
