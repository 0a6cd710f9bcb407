"""XLA flags that must be set before jax starts its backend.

On CPU, XLA's fusion emitters make MJX's tree kinematics grow exponentially with chain depth
(the Panda's kinematics: 4.6 s a call instead of 1.2 ms; docs/performance.md, "MJX on a CPU").
``--xla_cpu_use_fusion_emitters=false`` avoids it on jaxlib 0.10 (the CPU machines). jaxlib 0.11
(the GPU machine) no longer knows the flag and aborts at start-up if it is set, so it is added
only where the installed jaxlib accepts it.

The command line (``netm-jax``) also asks for one CPU device per core (``host_devices=True``): XLA's
CPU client otherwise has one device, and a run's vmapped seeds then share one program that two
cores ran only 1.25x faster than one. Split over one device per core (:mod:`netm_jax.sharding`, the
``--devices`` default: all that divide the seeds), each core runs its own block of seeds:
``benchmarks/cpu_vs_sb3.py`` times both. A count already in ``XLA_FLAGS`` is kept. Importing this
module does not import jax.

Tests and CI smoke runs compile far more than they compute: ``fast_compile=True`` asks XLA's CPU
backend for a low LLVM optimisation level without its expensive passes (``FAST_COMPILE_FLAGS``): the
tests' tiny MJX training chunk compiles in about 13 s instead of 45 s on a 2-core CPU and runs no slower
at its tiny shapes. The level is 1, not 0: at 0 XLA miscompiled programs of this project on 2-core AMD
EPYCs (a NaN actor gradient from finite inputs in a lockstep program, NaN losses from the learner with
the fusion emitters, a NaN loss and seeds no longer equal to separate runs in the tiny training chunk),
all finite and correct at levels 1 and 2. The rounding moves with the level (the chunk's summed reward
in the 7th digit), and two programs that are bitwise equal at the default (the learner's select and
always calls) can differ in the last bit: a check of bitwise equality compares runs that call the same
programs (a resumed run does: ``cpu_loop.KeepSchedule``), or compares to float32 rounding
(tests/test_learn_keep.py). Training runs keep XLA's default: their code runs slower without LLVM's
optimisations.
"""

from __future__ import annotations

import os
from importlib import metadata

CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"
HOST_DEVICES_FLAG = "--xla_force_host_platform_device_count"
FAST_COMPILE_FLAGS = ("--xla_backend_optimization_level=1", "--xla_llvm_disable_expensive_passes=true")


def _jaxlib_accepts_flag() -> bool:
    try:
        major, minor = (int(p) for p in metadata.version("jaxlib").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return False
    return (major, minor) < (0, 11)


def learner_compiler_options(platform: str) -> dict:
    """XLA options for the CPU backend's per-step learner programs (``cpu_loop.learner_call``), and for
    its jitted loop's chunks (``cpu_loop="jit"``, ``cpu_loop.jit_episodes``), on ``platform``: XLA's fusion
    emitters back on for them alone. ``CPU_FLAG`` turns the emitters off for the whole process, for MJX's
    kinematics; the SAC update and the replays' draws have no such loop, and with the emitters the call at
    eight agents runs 5-12 % faster on a 2-core Xeon (at one agent the gain is within that VM's noise).
    Nothing where the flag does not apply: another platform, or a jaxlib without it, or a process compiling
    at LLVM's level 0, where the emitters' learner computed NaN losses in the first episode of updates on a
    2-core AMD EPYC (finite at level 1, and at level 0 without the emitters)."""
    if platform != "cpu" or not _jaxlib_accepts_flag() or _optimization_level_zero():
        return {}
    return {"xla_cpu_use_fusion_emitters": True}


def _optimization_level_zero() -> bool:
    """Whether this process's ``XLA_FLAGS`` ask for LLVM's level 0 (the last such flag is the one XLA keeps)."""
    levels = [
        f.split("=", 1)[1]
        for f in os.environ.get("XLA_FLAGS", "").split()
        if f.startswith("--xla_backend_optimization_level=")
    ]
    return bool(levels) and levels[-1] == "0"


def cpu_cores() -> int:
    """The cores this process may run on (its affinity mask, where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def apply_cpu_flags(host_devices: bool = False, fast_compile: bool = False) -> None:
    """Add the CPU flags jax needs here to ``XLA_FLAGS`` (before jax starts its backend; after, they
    do nothing). ``host_devices``: also one CPU device per core, unless ``XLA_FLAGS`` sets a count.
    ``fast_compile``: also ``FAST_COMPILE_FLAGS`` (those not set already), for tests and smoke runs."""
    before = flags = os.environ.get("XLA_FLAGS", "")
    if "--xla_cpu_use_fusion_emitters" not in flags and _jaxlib_accepts_flag():
        flags = f"{flags} {CPU_FLAG}"
    if fast_compile:
        flags = " ".join([flags] + [f for f in FAST_COMPILE_FLAGS if f.split("=")[0] not in flags])
    cores = cpu_cores() if host_devices else 1
    if cores > 1 and HOST_DEVICES_FLAG not in flags:
        flags = f"{flags} {HOST_DEVICES_FLAG}={cores}"
    if flags != before:
        os.environ["XLA_FLAGS"] = flags.strip()
