"""Timing a jitted training chunk the same way in every benchmark: the first call (compile
included) and a second, steady call of the same shape. Imported by the scripts beside it (run as
``python benchmarks/NAME.py``, which puts this folder on the path)."""

from __future__ import annotations

import os
import platform
import time

import jax


def cpu_machine() -> str:
    """The CPU a figure was measured on, as the results files name it: "x86_64, 2 cores"."""
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"


def first_and_steady(chunk, ts, episodes: int):
    """``chunk(ts, episodes) -> (ts, metrics)`` called twice: (ts, first call s, steady call s)."""
    times = []
    for _ in range(2):
        t0 = time.perf_counter()
        ts, m = chunk(ts, episodes)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - t0)
    return ts, times[0], times[1]
