"""Run-folder logging: per-episode metrics for every seed as JSONL, and TensorBoard event files.

Every metric is a float32 of the training program; a row writes each as the shortest decimal that reads
back to the same float32 (``0.4``, not ``0.4000000059604645``), and :func:`read_metrics` reads it back to
exactly that float32. A finished run's ``metrics.jsonl`` may be archived as ``metrics.jsonl.gz`` (a
committed study's runs are, see ``experiments.merge``); everything that reads metrics reads either."""

from __future__ import annotations

import gzip
import json
import os
import pathlib
import shutil

import numpy as np

from netm_jax.files import write_atomic

METRICS = "metrics.jsonl"
ARCHIVED = METRICS + ".gz"


class RunLogger:
    def __init__(self, run_dir: pathlib.Path, seeds: int, tensorboard: bool = True, tracker=None):
        """``tracker``: another destination of each row (netm_jax/tracking.py), or None."""
        self.path = run_dir / METRICS
        self._file = self.path.open("a")
        self.seeds = seeds
        self._tb = _tensorboard_writer(run_dir) if tensorboard else None
        self._tracker = tracker

    def write(self, first_episode: int, metrics: dict):
        """``metrics``: name -> array (seeds, n_episodes). One write, flushed to the disk before it returns:
        a checkpoint written after it never covers episodes whose rows a power cut could lose."""
        arrays = {k: np.asarray(v) for k, v in metrics.items()}
        n = next(iter(arrays.values())).shape[1]
        rows = []
        for e in range(n):
            for s in range(self.seeds):
                row = {"episode": first_episode + e + 1, "seed": s}
                row.update({k: shortest(v[s, e]) for k, v in arrays.items()})
                rows.append(json.dumps(row) + "\n")
        self._file.write("".join(rows))
        self._file.flush()
        os.fsync(self._file.fileno())
        if self._tb is not None:
            _tensorboard_means(self._tb, first_episode, arrays)
        if self._tracker is not None:
            self._tracker.log(first_episode, arrays)

    def close(self):
        try:
            self._file.close()
        except OSError:  # a full disk: the rows it could not write are after the last checkpoint anyway
            pass
        if self._tb is not None:
            self._tb.close()
        if self._tracker is not None:
            self._tracker.close()


def _tensorboard_writer(run_dir: pathlib.Path, suffix: str = ""):
    """``suffix``: a file name of its own (an events file is named by the second it opened in)."""
    from tensorboardX import SummaryWriter

    return SummaryWriter(str(run_dir / "tensorboard"), filename_suffix=suffix)


def _tensorboard_means(tb, first_episode: int, arrays: dict) -> None:
    """Each metric's mean over the seeds, per episode, as ``mean/<metric>``."""
    n = next(iter(arrays.values())).shape[1]
    for e in range(n):
        for k, v in arrays.items():
            tb.add_scalar(f"mean/{k}", float(v[:, e].mean()), first_episode + e + 1)
    tb.flush()


def rebuild_tensorboard(run_dir: pathlib.Path) -> None:
    """``tensorboard/`` written again from the metrics rows (a resumed run's, cut back to its checkpoint),
    so that the episodes a killed call logged after its last checkpoint do not show twice."""
    run_dir = pathlib.Path(run_dir)
    shutil.rmtree(run_dir / "tensorboard", ignore_errors=True)
    if not has_metrics(run_dir):
        return
    metrics = read_metrics(run_dir)
    tb = _tensorboard_writer(run_dir, ".rebuilt") if metrics else None
    if tb is None:
        return
    # The float32 values the rows were written from, so that the means are those the first call logged.
    _tensorboard_means(tb, 0, {k: v.astype(np.float32) for k, v in metrics.items()})
    tb.close()


def shortest(x) -> float:
    """``x`` as a float32, as the Python float with the shortest repr that reads back to it (non-finite kept)."""
    return float(str(np.float32(x)))


def has_metrics(run_dir) -> bool:
    run_dir = pathlib.Path(run_dir)
    return (run_dir / METRICS).is_file() or (run_dir / ARCHIVED).is_file()


def metrics_text(run_dir) -> str:
    """The run's metrics rows as text, from ``metrics.jsonl`` or else its archive."""
    run_dir = pathlib.Path(run_dir)
    if (run_dir / METRICS).is_file():  # a run continued after archiving writes here: the newer record
        return (run_dir / METRICS).read_text()
    if (run_dir / ARCHIVED).is_file():
        return gzip.decompress((run_dir / ARCHIVED).read_bytes()).decode()
    raise FileNotFoundError(f"{run_dir}: no {METRICS} or {ARCHIVED}")


def archive_metrics(run_dir) -> None:
    """Replace a finished run's ``metrics.jsonl`` by ``metrics.jsonl.gz`` (byte-stable: no name or
    time in the gzip header, so the same rows give the same file)."""
    run_dir = pathlib.Path(run_dir)
    src = run_dir / METRICS
    if not src.is_file():
        return
    write_atomic(run_dir / ARCHIVED, gzip.compress(src.read_bytes(), compresslevel=9, mtime=0))
    src.unlink()


def read_metrics(run_dir) -> dict:
    """metrics.jsonl (or its archive) -> name -> array (seeds, episodes) of float64 holding the rows' float32
    values (NaN where a row is missing)."""
    rows = [json.loads(line) for line in metrics_text(run_dir).splitlines() if line]
    if not rows:
        return {}
    seeds = max(r["seed"] for r in rows) + 1
    episodes = max(r["episode"] for r in rows)
    keys = [k for k in rows[0] if k not in ("episode", "seed")]
    out = {k: np.full((seeds, episodes), np.nan) for k in keys}
    for r in rows:
        for k in keys:
            out[k][r["seed"], r["episode"] - 1] = np.float32(r[k])  # the float32 the row was written from
    return out
