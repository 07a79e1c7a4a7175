"""simdepth simulation side: MuJoCo scenes, simulated cameras, datasets and Gymnasium environments."""

import os

# MuJoCo picks its GL backend at import time; default to head-less EGL (see envs.gl).
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
