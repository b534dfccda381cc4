"""The host side: the paper's robot loop (Fig. 2) around the pure core.

Every module talks to the hardware only through the two seams of `jaxcur.robot.seams`:
a `Camera` and an `Arm`. `pipeline/` is the paper's pipeline, `backends/` what sits behind
the seams (the MuJoCo stand-in `backends.sim` is the default), `simtools/` the stand-in's
tools, `reporting/` the figures and video, and `play` the 12-step loop of §III-B.
"""
