"""simdepth simulation side: MuJoCo scenes, simulated cameras, datasets and Gymnasium environments."""

import os

# MuJoCo picks its GL backend at import time; default to head-less EGL (see envs.gl).
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

# Gymnasium ids (SimDepth/PointNav-*-v0). Gymnasium 1.x loads no plugin entry points, so the
# ids are registered when this package is imported.
from envs import registration as _registration  # noqa: E402, F401
