"""Timing a jitted training chunk the same way in every benchmark: the first call (compile
included) and a second, steady call of the same shape. Imported by the scripts beside it (run as
``python benchmarks/NAME.py``, which puts this folder on the path)."""

from __future__ import annotations

import os
import platform
import time

import jax


def cpu_machine() -> str:
    """The CPU a figure was measured on, as the results files name it: "AMD EPYC, x86_64, 2 cores".
    The model comes from /proc/cpuinfo where there is one: the lent 2-core VMs differ by it, and so do
    the figures (our one-agent CPU training: 89-91 env steps/s on a Xeon in session 26, 168-186 on
    an EPYC in session 34; benchmarks/NOTES.md)."""
    base = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    model = cpu_model()
    return f"{model}, {base}" if model else base


def cpu_model(cpuinfo: str = "/proc/cpuinfo") -> str:
    """The first processor's "model name" of ``cpuinfo``, with its "cpu family" and "model" numbers where
    given ("AMD EPYC (family 25 model 1)": a VM's name alone may not tell Zen 3 from Zen 4, and session 35
    met a fault of one generation); "" where the file or the name is missing."""
    fields = {}
    try:
        with open(cpuinfo) as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if not key and fields:  # the first processor's block has ended
                    break
                fields.setdefault(key, " ".join(value.split()))
    except OSError:
        pass
    name = fields.get("model name", "")
    if name and fields.get("cpu family") and fields.get("model"):
        name += f" (family {fields['cpu family']} model {fields['model']})"
    return name


def first_and_steady(chunk, ts, episodes: int):
    """``chunk(ts, episodes) -> (ts, metrics)`` called twice: (ts, first call s, steady call s)."""
    times = []
    for _ in range(2):
        t0 = time.perf_counter()
        ts, m = chunk(ts, episodes)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - t0)
    return ts, times[0], times[1]
