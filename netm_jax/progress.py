"""The progress line a training run prints after each chunk."""

from __future__ import annotations

import sys
import time

import numpy as np


class Progress:
    """One line per chunk. Steps/s is over the latest chunk, so the first line (which includes
    compilation) is the only slow one."""

    def __init__(self, total: int, stream=sys.stderr, enabled: bool = True):
        self.total, self.stream, self.enabled = total, stream, enabled
        self.last_t, self.last_steps = time.perf_counter(), 0

    def update(self, done: int, env_steps: int, metrics: dict):
        now = time.perf_counter()
        rate = (env_steps - self.last_steps) / max(now - self.last_t, 1e-9)
        self.last_t, self.last_steps = now, env_steps
        if not self.enabled:
            return
        last = {k: float(np.mean(np.asarray(v)[:, -1])) for k, v in metrics.items()}
        width = 24
        filled = int(width * done / self.total)
        self.stream.write(
            f"[{'#' * filled}{'.' * (width - filled)}] episode {done}/{self.total} | {rate:,.0f} steps/s | "
            f"acc {100 * last['accuracy']:.1f}% | safe {100 * last['safe_rate']:.1f}% | reward {last['reward']:.0f}\n"
        )
        self.stream.flush()
