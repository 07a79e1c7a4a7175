"""Head-less OpenGL backend selection for MuJoCo's off-screen renderer.

MuJoCo reads ``MUJOCO_GL`` when it is first imported, so :mod:`envs` sets it (to ``egl``) before
anything imports ``mujoco``. The context class itself is chosen here, trying EGL and then OSMesa,
so that a machine with only one of them still renders.
"""

from __future__ import annotations

import importlib
import os

from simdepth.errors import SimdepthError

_BACKENDS = ("egl", "osmesa")
_chosen: tuple[str, type] | None = None


class GLBackendError(SimdepthError, RuntimeError):
    """No head-less OpenGL backend could create a context."""


_HELP = (
    "No head-less OpenGL backend works on this machine (tried: {tried}).\n"
    "Install one of them, for example on Debian/Ubuntu:\n"
    "  EGL (preferred):  apt-get install libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri\n"
    "  OSMesa:           apt-get install libosmesa6\n"
    "then set MUJOCO_GL=egl (or osmesa). Errors:\n{errors}"
)


def gl_context_class() -> tuple[str, type]:
    """Return ``(backend_name, GLContext class)`` for the first backend that makes a context.

    ``MUJOCO_GL`` restricts the choice to that backend when set; otherwise EGL is tried, then OSMesa.
    Raises :class:`GLBackendError` naming the system packages to install when none works.
    """
    global _chosen
    if _chosen is not None:
        return _chosen
    wanted = os.environ.get("MUJOCO_GL", "").strip().lower()
    candidates = (wanted,) if wanted in _BACKENDS else _BACKENDS
    errors = []
    for name in candidates:
        try:
            cls = importlib.import_module(f"mujoco.{name}").GLContext
            probe = cls(8, 8)
            probe.make_current()
            probe.free()
        except Exception as err:  # noqa: BLE001 - every failure means "try the next backend"
            errors.append(f"  {name}: {type(err).__name__}: {err}")
            continue
        _chosen = (name, cls)
        return _chosen
    raise GLBackendError(
        _HELP.format(tried=", ".join(candidates), errors="\n".join(errors) or "  (none)")
    )
