"""A run folder's checks before anything is written to it, and its preparation.

Every refusal here comes before training starts and changes nothing on disk: ``--out`` is a file,
it holds a run and ``--overwrite`` is off, ``--resume`` names a folder with no run, or its disk has
no room for the run's checkpoints (where ``--overwrite`` would delete an old run, that run's bytes
count as free, so that a refusal for room never loses it). ``runner.RunFolder`` calls them in that
order, then ``prepare_run_dir``.
"""

from __future__ import annotations

import pathlib
import shutil

from netm_jax import checkpoint
from netm_jax.validation import ConfigError

RUN_MARKERS = ("config.json", "metrics.jsonl", "metrics.jsonl.gz", "checkpoints")


def holds_run(run_dir: pathlib.Path) -> bool:
    return run_dir.is_dir() and any((run_dir / m).exists() for m in RUN_MARKERS)


def check_run_dir(out: str, overwrite: bool, resume: bool = False) -> pathlib.Path:
    """The refusals that change nothing: ``out`` is a file, or holds a run and ``overwrite`` is off;
    with ``resume``, ``out`` holds no run to continue."""
    run_dir = pathlib.Path(out)
    if resume:
        if not (run_dir / "config.json").is_file():
            raise ConfigError(f"--resume: {out!r} holds no run (config.json is missing)")
        return run_dir
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError(f"--out {out!r} exists and is not a folder")
    if holds_run(run_dir) and not overwrite:
        raise ConfigError(f"--out {out!r} already holds a run; pass --overwrite to replace it (nothing was changed)")
    return run_dir


def check_room_for_run(out: str, overwrite: bool, state_bytes: int, keep: int) -> None:
    """Whether ``out``'s disk holds a new run's checkpoints, before anything there is replaced: the
    space of the run that ``overwrite`` would delete counts as free."""
    run_dir = pathlib.Path(out).absolute()
    existing = run_dir
    while not existing.exists():
        existing = existing.parent
    freed = 0
    if overwrite and holds_run(run_dir):
        freed = sum(f.stat().st_size for f in run_dir.rglob("*") if f.is_file() and not f.is_symlink())
    checkpoint.check_free_space(existing, state_bytes, keep, freed=freed, out=out)


def prepare_run_dir(out: str, overwrite: bool) -> pathlib.Path:
    run_dir = check_run_dir(out, overwrite)
    if holds_run(run_dir):
        for m in ("config.json", "metrics.jsonl", "metrics.jsonl.gz", "agent.msgpack", "summary.json", checkpoint.WALL_FILE):
            (run_dir / m).unlink(missing_ok=True)
        for d in ("tensorboard", "checkpoints"):
            shutil.rmtree(run_dir / d, ignore_errors=True)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".write-test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as err:
        raise ConfigError(f"--out {out!r} is not writable: {err.strerror}") from None
    return run_dir
