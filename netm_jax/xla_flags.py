"""XLA flags that must be set before jax starts its backend.

On CPU, XLA's fusion emitters make MJX's tree kinematics grow exponentially with chain depth
(the Panda's kinematics: 4.6 s a call instead of 1.2 ms; DESIGN.md, "A trap on CPU").
``--xla_cpu_use_fusion_emitters=false`` avoids it on jaxlib 0.10 (our CPU machines). jaxlib 0.11
(the GPU machine) no longer knows the flag and aborts at start-up if it is set, so it is added
only where the installed jaxlib accepts it.

The command line (``netm-jax``) also asks for one CPU device per core (``host_devices=True``): XLA's
CPU client otherwise has one device, and a run's vmapped seeds then share one program that two
cores ran only 1.25x faster than one (the learner's call at one seed, session 23's probe). Split
over one device per core (:mod:`netm_jax.sharding`, the ``--devices`` default: all that divide
the seeds), each core runs its own block of seeds: ``benchmarks/cpu_vs_sb3.py`` times both. A
count already in ``XLA_FLAGS`` is kept. Importing this module does not import jax.
"""

from __future__ import annotations

import os
from importlib import metadata

CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"
HOST_DEVICES_FLAG = "--xla_force_host_platform_device_count"


def _jaxlib_accepts_flag() -> bool:
    try:
        major, minor = (int(p) for p in metadata.version("jaxlib").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return False
    return (major, minor) < (0, 11)


def cpu_cores() -> int:
    """The cores this process may run on (its affinity mask, where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def apply_cpu_flags(host_devices: bool = False) -> None:
    """Add the CPU flags jax needs here to ``XLA_FLAGS`` (before jax starts its backend; after, they
    do nothing). ``host_devices``: also one CPU device per core, unless ``XLA_FLAGS`` sets a count."""
    before = flags = os.environ.get("XLA_FLAGS", "")
    if "--xla_cpu_use_fusion_emitters" not in flags and _jaxlib_accepts_flag():
        flags = f"{flags} {CPU_FLAG}"
    cores = cpu_cores() if host_devices else 1
    if cores > 1 and HOST_DEVICES_FLAG not in flags:
        flags = f"{flags} {HOST_DEVICES_FLAG}={cores}"
    if flags != before:
        os.environ["XLA_FLAGS"] = flags.strip()
