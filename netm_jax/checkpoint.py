"""Checkpoints of the whole training state with orbax-checkpoint.

The training state (agents, optimisers, targets, every replay structure, RNG keys, counters) is
one pytree, so a checkpoint is that pytree under ``RUN_DIR/checkpoints/<episode>``. Orbax writes
into a temporary folder and renames it when complete, so a process killed mid-write leaves the
previous checkpoint as the latest complete one. The metric history is the run's
``metrics.jsonl``; on resume the rows after the checkpoint's episode are dropped, so metrics and
state always agree.
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
from typing import Optional

import jax
import orbax.checkpoint as ocp

from netm_jax import logger
from netm_jax.validation import ConfigError


def write_atomic(path: pathlib.Path, text: str) -> None:
    """Write a file whole or not at all: a process killed mid-write leaves the old file intact."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def check_free_space(
    run_dir: pathlib.Path, state_bytes: int, keep: int, freed: int = 0, out: str | None = None
) -> None:
    """Refuse to start when the folder cannot hold ``keep`` checkpoints plus the one being written.
    ``freed``: bytes the run would delete first (an overwritten run); ``out``: the folder's name in
    the message when ``run_dir`` is where it will be made (its nearest existing parent)."""
    need = (keep + 1) * state_bytes
    free = shutil.disk_usage(run_dir).free + freed
    if free < need:
        raise ConfigError(
            f"--out {out or str(run_dir)!r} has {free / 2**30:.2f} GiB free; {keep} checkpoints of this run "
            f"(keep_checkpoints={keep}) plus the one being written need about {need / 2**30:.2f} GiB"
        )


def manager(run_dir: pathlib.Path, keep: int) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(max_to_keep=keep, enable_async_checkpointing=False, create=True)
    # The handler named up front lets item_metadata read a step's shapes before any restore.
    return ocp.CheckpointManager(
        (run_dir / "checkpoints").absolute(), options=options, item_handlers=ocp.StandardCheckpointHandler()
    )


def save(mngr: ocp.CheckpointManager, episode: int, state) -> None:
    mngr.save(episode, args=ocp.args.StandardSave(state), force=True)
    mngr.wait_until_finished()


def restore_latest(mngr: ocp.CheckpointManager, template, at: Optional[int] = None):
    """(episode, state) of the latest complete checkpoint (or the one at episode ``at``, the latest
    when None), or (0, None) when there is none (the run was stopped before its first one, or
    ``at`` is 0); ``template`` gives shapes and dtypes."""
    if at is not None and at not in mngr.all_steps() and at != 0:
        raise ConfigError(f"{mngr.directory} holds no checkpoint at episode {at} (it holds {sorted(mngr.all_steps())})")
    step = mngr.latest_step() if at is None else (at or None)
    if step is None:
        return 0, None
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, template)
    check_matches(mngr, step, abstract)
    try:
        state = mngr.restore(step, args=ocp.args.StandardRestore(abstract))
    except Exception as err:  # any mismatch becomes one clear line
        raise ConfigError(
            f"checkpoint {mngr.directory}/{step} does not match this run's config (shapes or structure differ): "
            f"{str(err).splitlines()[0][:300]}"
        ) from None
    return step, state


def check_matches(mngr: ocp.CheckpointManager, step: int, abstract) -> None:
    """Refuse a checkpoint whose arrays differ from the run's (``abstract``: shapes and dtypes) by
    name, before reading any: a restore that fails midway leaves orbax's read coroutines
    unawaited, and its error names a TensorStore spec rather than the field."""
    meta = mngr.item_metadata(step)
    if meta is None:  # no metadata on disk to compare: the restore's own error stands
        return
    held = ocp.tree.to_flat_dict(getattr(meta, "tree", meta))
    want = ocp.tree.to_flat_dict(abstract)
    where = f"checkpoint {mngr.directory}/{step} does not match this run's config"
    for name in sorted(set(held) ^ set(want)):
        side = "only the checkpoint" if name in held else "only this run's config"
        raise ConfigError(f"{where}: {'.'.join(name)} is in {side} (another replay, algo or config structure)")
    for name in sorted(want):
        h, w = held[name], want[name]
        if tuple(h.shape) != tuple(w.shape) or h.dtype != w.dtype:
            raise ConfigError(
                f"{where}: {'.'.join(name)} is {h.dtype}{list(h.shape)} in the checkpoint, "
                f"{w.dtype}{list(w.shape)} for this config (a capacity, seed count or size differs)"
            )


def steps(run_dir: pathlib.Path) -> list:
    """The episodes a run folder holds complete checkpoints at, oldest first."""
    if not (run_dir / "checkpoints").is_dir():
        return []
    mngr = manager(run_dir, 1_000_000)
    try:
        return sorted(mngr.all_steps())
    finally:
        mngr.close()


WALL_FILE = "wall.json"


def record_wall(run_dir: pathlib.Path, episode: int, elapsed_s: float) -> None:
    """Note the run's wall-clock from its start to the checkpoint at ``episode``, across calls."""
    path = run_dir / WALL_FILE
    at = json.loads(path.read_text())["elapsed_s_at_episode"] if path.is_file() else {}
    at[str(episode)] = elapsed_s
    write_atomic(path, json.dumps({"elapsed_s_at_episode": at}, indent=2))


def wall_at(run_dir: pathlib.Path, episode: int) -> Optional[float]:
    """The wall-clock the run had spent when it wrote the checkpoint at ``episode``: 0 at episode 0
    (a restart from scratch), None when no record of it exists (a run from before the record)."""
    if episode == 0:
        return 0.0
    path = run_dir / WALL_FILE
    if not path.is_file():
        return None
    return json.loads(path.read_text())["elapsed_s_at_episode"].get(str(episode))


def truncate_metrics(run_dir: pathlib.Path, episode: int) -> None:
    """Keep only metrics.jsonl rows up to ``episode`` (those the checkpoint's state produced). An
    archived run (``metrics.jsonl.gz``) that is continued goes back to a plain ``metrics.jsonl``."""
    path = run_dir / logger.METRICS
    if not logger.has_metrics(run_dir):
        return
    rows = [line for line in logger.metrics_text(run_dir).splitlines() if line.strip()]
    keep = []
    for line in rows:
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            break  # a line cut short by a kill: everything after it is newer than any checkpoint
        if row["episode"] <= episode:
            keep.append(line)
    write_atomic(path, "".join(k + "\n" for k in keep))
    (run_dir / logger.ARCHIVED).unlink(missing_ok=True)
