"""What an ``--out`` folder must pass before a run opens it, and its preparation for a new run.

Every refusal here changes nothing: ``--out`` is a file, it holds a run and ``--overwrite`` is off,
``--resume`` names a folder with no run, ``--overwrite`` would follow a symbolic link out of the folder,
the early stops are out of range, or the disk has no room for the run's checkpoints (where
``--overwrite`` would delete an old run, that run's bytes count as free, so that a refusal for room
never loses it).
"""

from __future__ import annotations

import os
import pathlib
import shutil

from netm_jax import checkpoint, logger, validation
from netm_jax.files import write_atomic
from netm_jax.validation import ConfigError

RUN_MARKERS = ("config.json", logger.METRICS, logger.ARCHIVED, "checkpoints")
# What --overwrite deletes: the run's own files and folders, nothing else the folder holds.
RUN_FILES = (
    "config.json",
    logger.METRICS,
    logger.ARCHIVED,
    "agent.msgpack",
    "summary.json",
    "gail_prefill.json",
    "diagnostic.json",
    checkpoint.WALL_FILE,
)
RUN_FOLDERS = ("tensorboard", "checkpoints", "corrupt_checkpoints")


def holds_run(run_dir: pathlib.Path) -> bool:
    return run_dir.is_dir() and any((run_dir / m).exists() for m in RUN_MARKERS)


def check_run_dir(out: str, overwrite: bool, resume: bool = False) -> pathlib.Path:
    """The refusals that change nothing: ``out`` is a file, or holds a run and ``overwrite`` is off, or
    ``overwrite`` would delete through a symbolic link; with ``resume``, ``out`` holds no run to continue."""
    run_dir = pathlib.Path(out)
    if resume:
        if not (run_dir / "config.json").is_file():
            raise ConfigError(f"--resume: {out!r} holds no run (config.json is missing)")
        return run_dir
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError(f"--out {out!r} exists and is not a folder")
    if holds_run(run_dir) and not overwrite:
        raise ConfigError(f"--out {out!r} already holds a run; pass --overwrite to replace it (nothing was changed)")
    if overwrite and run_dir.is_dir():
        for name in RUN_FILES + RUN_FOLDERS:
            if (run_dir / name).is_symlink():
                raise ConfigError(
                    f"--overwrite: {out}/{name} is a symbolic link (to {os.readlink(run_dir / name)}); --overwrite "
                    "deletes a run's files, never what a link points to: remove the link or pick another --out "
                    "(nothing was changed)"
                )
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
    """The folder made (or an old run in it deleted, with ``overwrite``) and checked writable."""
    run_dir = check_run_dir(out, overwrite)
    if holds_run(run_dir):
        for name in RUN_FILES:
            (run_dir / name).unlink(missing_ok=True)
        for name in RUN_FOLDERS:
            shutil.rmtree(run_dir / name, ignore_errors=True)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".write-test"
        write_atomic(probe, "ok")
        probe.unlink()
    except OSError as err:
        raise ConfigError(f"--out {out!r} is not writable: {err.strerror}") from None
    return run_dir


def check_stops(stop_accuracy, stop_after) -> None:
    """The early stops, checked before anything is written. Accuracy is a fraction of episodes (the
    progress line prints it as a percentage), so 62.69 for the paper's 62.69 % would never be reached."""
    if stop_accuracy is not None:
        try:
            validation.number("stop_accuracy", stop_accuracy, 0.0, 1.0, lo_open=True)
        except ConfigError as e:
            raise ConfigError(f"{e} (a fraction of episodes: 0.6269 for 62.69 %)") from None
    if stop_after is not None:
        validation.number("stop_after", stop_after, 1, None, integer=True)
