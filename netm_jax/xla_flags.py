"""XLA flags that must be set before jax starts its backend.

On CPU, XLA's fusion emitters make MJX's tree kinematics grow exponentially with chain depth
(the Panda's kinematics: 4.6 s a call instead of 1.2 ms; DESIGN.md, "A trap on CPU").
``--xla_cpu_use_fusion_emitters=false`` avoids it on jaxlib 0.10 (our CPU machines). jaxlib 0.11
(the GPU machine) no longer knows the flag and aborts at start-up if it is set, so it is added
only where the installed jaxlib accepts it. Importing this module does not import jax.
"""

from __future__ import annotations

import os
from importlib import metadata

CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"


def _jaxlib_accepts_flag() -> bool:
    try:
        major, minor = (int(p) for p in metadata.version("jaxlib").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return False
    return (major, minor) < (0, 11)


def apply_cpu_flags() -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    if "--xla_cpu_use_fusion_emitters" not in flags and _jaxlib_accepts_flag():
        os.environ["XLA_FLAGS"] = f"{flags} {CPU_FLAG}".strip()
