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

Tests and CI smoke runs compile far more than they compute: ``fast_compile=True`` asks XLA's CPU
backend for a low LLVM optimisation level without its expensive passes (``FAST_COMPILE_FLAGS``). At
level 0 the tests' tiny MJX training chunk compiled in 11 s instead of 45 s (its init program 1.2 s
instead of 14.6 s) on a 2-core Xeon, and ran no slower at its tiny shapes. The rounding moves (that
chunk's summed reward in the 7th digit), and two programs that are bitwise equal at the default (the
learner's select and always calls) can differ in the last bit there: a check of bitwise equality must
compare runs that call the same programs (a resumed run does: ``train_loops.KeepSchedule``), or compare
to float32 rounding (tests/test_learn_keep.py).
Level 1 since session 48: level 0 miscompiled four times on 2-core AMD EPYCs (sessions 34, 35, 45 and
48; benchmarks/NOTES.md). Session 34: a NaN actor gradient from finite inputs inside a lockstep program
(``tests/lockstep_runs.py``, which ran at 1 from then); session 35: the emitters' learner (below). Session 48: after the distance search moved onto components (envs/distance.py), test_train's
tiny chunk gave a NaN loss, and its vmapped seeds no longer equalled separate runs, at level 0 only;
both tests pass at levels 1 and 2, and the env step alone is finite and the same at 0. Session 34 measured
the tests' tiny chunk at 10.3 s to compile at level 0 and 13.5 s at 1.
Training runs keep XLA's default: their code runs slower without LLVM's optimisations.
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
    """XLA options for the CPU backend's per-step learner programs (``train_loops.learner_call``), and for
    its jitted loop's chunks (``cpu_loop="jit"``, ``train_loops.run_jitted``), on ``platform``: XLA's fusion
    emitters back on for them alone. ``CPU_FLAG`` turns the emitters off for
    the whole process, for MJX's kinematics (DESIGN.md, "A trap on CPU"); the SAC update and the
    replays' draws have no such loop, and with the emitters the call at eight agents ran 5-12 % faster
    on a 2-core Xeon; at one agent the gain is within that VM's noise (-6 to +16 %:
    benchmarks/results/cpu_update_emitters.md, benchmarks/NOTES.md session 26). Nothing where the
    flag does not apply: another platform, or a jaxlib without it, or a process compiling at LLVM's
    level 0 (the tests' mode until session 48; ``FAST_COMPILE_FLAGS`` is level 1 now): there the emitters' learner computed NaN losses
    in the first episode of updates on a 2-core AMD EPYC (Zen 3; finite at level 1, and at level 0 without
    the emitters, with the same figures: benchmarks/NOTES.md session 35)."""
    if platform != "cpu" or not _jaxlib_accepts_flag() or _optimization_level_zero():
        return {}
    return {"xla_cpu_use_fusion_emitters": True}


def _optimization_level_zero() -> bool:
    """Whether this process's ``XLA_FLAGS`` ask for LLVM's level 0 (the last such flag is the one XLA keeps)."""
    levels = [f.split("=", 1)[1] for f in os.environ.get("XLA_FLAGS", "").split()
              if f.startswith("--xla_backend_optimization_level=")]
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
