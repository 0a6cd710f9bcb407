"""Run-folder logging: per-episode metrics for every seed as JSONL, and TensorBoard event files."""

from __future__ import annotations

import json
import pathlib

import numpy as np


class RunLogger:
    def __init__(self, run_dir: pathlib.Path, seeds: int, tensorboard: bool = True):
        self.path = run_dir / "metrics.jsonl"
        self._file = self.path.open("a")
        self.seeds = seeds
        self._tb = None
        if tensorboard:
            try:
                from tensorboardX import SummaryWriter

                self._tb = SummaryWriter(str(run_dir / "tensorboard"))
            except ImportError:  # optional: JSONL is the record, TensorBoard a convenience
                self._tb = None

    def write(self, first_episode: int, metrics: dict):
        """``metrics``: name -> array (seeds, n_episodes)."""
        arrays = {k: np.asarray(v) for k, v in metrics.items()}
        n = next(iter(arrays.values())).shape[1]
        for e in range(n):
            episode = first_episode + e + 1
            for s in range(self.seeds):
                row = {"episode": episode, "seed": s}
                row.update({k: float(v[s, e]) for k, v in arrays.items()})
                self._file.write(json.dumps(row) + "\n")
            if self._tb is not None:
                for k, v in arrays.items():
                    self._tb.add_scalar(f"mean/{k}", float(v[:, e].mean()), episode)
        self._file.flush()
        if self._tb is not None:
            self._tb.flush()

    def close(self):
        self._file.close()
        if self._tb is not None:
            self._tb.close()


def read_metrics(run_dir) -> dict:
    """metrics.jsonl -> name -> array (seeds, episodes)."""
    rows = [json.loads(line) for line in (pathlib.Path(run_dir) / "metrics.jsonl").read_text().splitlines() if line]
    if not rows:
        return {}
    seeds = max(r["seed"] for r in rows) + 1
    episodes = max(r["episode"] for r in rows)
    keys = [k for k in rows[0] if k not in ("episode", "seed")]
    out = {k: np.full((seeds, episodes), np.nan) for k in keys}
    for r in rows:
        for k in keys:
            out[k][r["seed"], r["episode"] - 1] = r[k]
    return out
