"""The progress line a training run prints after each chunk."""

from __future__ import annotations

import sys
import time

import numpy as np


def clock(seconds: float) -> str:
    """12s, 3m05s, 1h02m: a duration as a progress line shows it."""
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


class Progress:
    """One whole line per chunk (no carriage returns: it reads the same in a terminal, a log file and a
    notebook). Steps/s and the time left are over the latest chunk, so the first line, which includes
    compilation, is the only slow one and has no estimate."""

    def __init__(self, total: int, stream=sys.stderr, enabled: bool = True, done: int = 0, env_steps: int = 0):
        """``done``, ``env_steps``: where a resumed run starts."""
        self.total, self.stream, self.enabled = total, stream, enabled
        self.start = self.last_t = time.perf_counter()
        self.last_done, self.last_steps, self.lines = done, env_steps, 0

    def update(self, done: int, env_steps: int, metrics: dict):
        now = time.perf_counter()
        dt = max(now - self.last_t, 1e-9)
        rate = (env_steps - self.last_steps) / dt
        first, self.lines = self.lines == 0, self.lines + 1
        left = (self.total - done) * dt / max(done - self.last_done, 1)
        self.last_t, self.last_steps, self.last_done = now, env_steps, done
        if not self.enabled:
            return
        eta = "" if first or done >= self.total else f", {clock(left)} left"
        last = {k: float(np.mean(np.asarray(v)[:, -1])) for k, v in metrics.items()}
        width = 24
        filled = int(width * done / self.total)
        bar = f"[{'#' * filled}{'.' * (width - filled)}]"
        self.stream.write(
            f"{bar} episode {done}/{self.total} | {clock(now - self.start)} in{eta} | "
            f"{rate:,.0f} steps/s | acc {100 * last['accuracy']:.1f}% | safe {100 * last['safe_rate']:.1f}% | "
            f"reward {last['reward']:.0f}\n"
        )
        self.stream.flush()
