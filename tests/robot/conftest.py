"""Robot-side tests: MuJoCo renders headless (Mesa's software EGL) unless told otherwise.

Set before any test module imports mujoco, which picks its GL backend at import.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
