"""Import mujoco.mjx quietly: it prints "Failed to import warp" to stdout when the optional MJX-Warp backend is
absent (it is: its wheel is too large for the GPU machine). Every module that imports brax or mujoco.mjx imports
this one first."""

import contextlib
import importlib
import io

with contextlib.redirect_stdout(io.StringIO()):
    importlib.import_module("mujoco.mjx")
