"""MuJoCo's OpenGL backend for headless rendering, chosen before MuJoCo is imported (it reads ``MUJOCO_GL`` once,
at import). Importing this module chooses it: where ``MUJOCO_GL`` is unset and no display is open, EGL where an
NVIDIA GPU is present, else OSMesa (Debian's ``libosmesa6``), each only where its library is installed: MuJoCo's
import fails on a backend it cannot load, so without one the variable stays unset (and rendering, only rendering,
fails with MuJoCo's own error). A ``MUJOCO_GL`` already set is kept."""

from __future__ import annotations

import ctypes.util
import os
import pathlib


def choose_gl(environ=os.environ) -> str:
    """The OpenGL backend MuJoCo will use, set in ``environ`` where it is not set yet."""
    if "MUJOCO_GL" not in environ and not environ.get("DISPLAY"):
        if pathlib.Path("/dev/nvidia0").exists() and ctypes.util.find_library("EGL"):
            environ["MUJOCO_GL"] = "egl"
        elif ctypes.util.find_library("OSMesa"):
            environ["MUJOCO_GL"] = "osmesa"
    return environ.get("MUJOCO_GL", "glfw")


choose_gl()
