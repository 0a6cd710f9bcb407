"""Checkpoints of the whole training state with orbax-checkpoint.

The training state (agents, optimisers, targets, every replay structure, RNG keys, counters) is
one pytree, so a checkpoint is that pytree under ``RUN_DIR/checkpoints/<episode>``. Orbax writes
into a temporary folder and renames it when complete, so a process killed mid-write leaves the
previous checkpoint as the latest complete one. Each step carries a digest of its content and the
list of its files with their sizes; a restore checks both, and a damaged step (flipped bits, a file
cut short or missing, junk metadata) is set aside for the newest intact one. The metric history is
the run's ``metrics.jsonl``; on resume the rows after the checkpoint's episode are dropped, so
metrics and state always agree.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import shutil
from typing import Optional

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp

from netm_jax import logger
from netm_jax.files import write_atomic
from netm_jax.replay import resize as replay_resize
from netm_jax.validation import ConfigError

DIGEST = "netm_jax_digest"  # the key of a step's content digest in its orbax metadata
FILES = "netm_jax_files.json"  # a step's files and their sizes, written beside them once orbax has finished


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


def manager(run_dir: pathlib.Path, keep: int, cleanup: bool = True) -> ocp.CheckpointManager:
    """``cleanup``: delete the temporary step folders a write cut short by a kill or a full disk left, so that
    their space comes back; only the run's own process (holding the folder's lock) may, never a reader."""
    options = ocp.CheckpointManagerOptions(
        max_to_keep=keep, enable_async_checkpointing=False, create=True, cleanup_tmp_directories=cleanup
    )
    # The handler named up front lets item_metadata read a step's shapes before any restore.
    return ocp.CheckpointManager(
        (run_dir / "checkpoints").absolute(), options=options, item_handlers=ocp.StandardCheckpointHandler()
    )


class _Damaged(Exception):
    """A step that cannot be read back as written: unreadable, cut short, or its digest differs."""


def _leaf_sums(x):
    """Two wrapping uint32 sums of a leaf's bit patterns, plain and weighted by position (Fletcher's
    checksum): a flipped bit or a moved word changes one of them. Integer sums, so any reduction order
    gives the same."""
    x = jnp.ravel(x)
    if x.dtype == jnp.bool_:
        u = x.astype(jnp.uint32)
    else:
        width = {4: jnp.uint32, 2: jnp.uint16, 1: jnp.uint8}[x.dtype.itemsize]
        u = jax.lax.bitcast_convert_type(x, width).astype(jnp.uint32)
    w = jnp.arange(1, u.size + 1, dtype=jnp.uint32)
    return jnp.stack([jnp.sum(u, dtype=jnp.uint32), jnp.sum(u * w, dtype=jnp.uint32)])


@jax.jit
def _tree_sums(state):
    return [_leaf_sums(x) for x in jax.tree.leaves(state)]


def content_digest(state) -> str:
    """A digest of a training state's content: each leaf's path, dtype, shape and :func:`_leaf_sums`,
    computed where the state lives, so that only the sums travel to the host."""
    h = hashlib.sha256()
    leaves = jax.tree_util.tree_flatten_with_path(state)[0]
    for (path, leaf), sums in zip(leaves, jax.device_get(_tree_sums(state))):
        h.update(
            f"{jax.tree_util.keystr(path)}|{leaf.dtype}|{tuple(leaf.shape)}|{int(sums[0])}|{int(sums[1])}\n".encode()
        )
    return h.hexdigest()


def save(mngr: ocp.CheckpointManager, episode: int, state) -> None:
    """The state at ``episode``, with the digest of its content in the step's own metadata (written in the
    same atomic step folder), so that a restore can tell a damaged checkpoint from a good one; then the
    list of the step's files and their sizes beside them, so that a restore refuses a step with a file cut
    short or missing before orbax reads any (a read that fails midway leaves orbax's reads unawaited)."""
    mngr.save(episode, args=ocp.args.StandardSave(state), force=True, custom_metadata={DIGEST: content_digest(state)})
    mngr.wait_until_finished()
    step_dir = pathlib.Path(mngr.directory) / str(episode)
    write_atomic(step_dir / FILES, json.dumps(_file_sizes(step_dir), indent=0))


def _file_sizes(step_dir: pathlib.Path) -> dict:
    return {
        str(f.relative_to(step_dir)): f.stat().st_size
        for f in sorted(step_dir.rglob("*"))
        if f.is_file() and f.name != FILES
    }


def _check_files(step_dir: pathlib.Path) -> None:
    """_Damaged where the step's files differ from the list written with it (a step without the list, from a
    process killed just after orbax finished it, is checked by its content digest alone)."""
    try:
        listed = json.loads((step_dir / FILES).read_text())
    except FileNotFoundError:
        return
    except ValueError:
        raise _Damaged(f"its {FILES} does not read") from None
    held = _file_sizes(step_dir)
    for name in sorted(set(listed) | set(held)):
        if listed.get(name) != held.get(name):
            what = "missing" if name not in held else "not written with it" if name not in listed else "cut or grown"
            raise _Damaged(f"{name} is {what} ({held.get(name)} bytes, written with {listed.get(name)})")


def discard_failed_write(mngr: ocp.CheckpointManager, episode: int) -> None:
    """Delete what a save at ``episode`` that raised (a full disk) left, so that its space comes back."""
    for tmp in pathlib.Path(mngr.directory).glob(f"{episode}.orbax-checkpoint-tmp*"):
        shutil.rmtree(tmp, ignore_errors=True)


def _restore_step(mngr: ocp.CheckpointManager, step: int, abstract):
    """The state at ``step``, verified against its digest. ConfigError: the step was written by another
    config (its metadata reads, and its arrays differ from this run's); _Damaged: anything else wrong."""
    _check_files(pathlib.Path(mngr.directory) / str(step))
    try:
        meta = mngr.item_metadata(step)
        expected = (mngr.metadata(step).custom_metadata or {}).get(DIGEST)
    except Exception as err:  # junk or missing metadata files
        raise _Damaged(f"its metadata does not read ({type(err).__name__}: {str(err).splitlines()[0][:120]})")
    read_as = check_matches(mngr, step, abstract, meta)
    if expected is None:
        raise _Damaged("it carries no content digest")
    try:
        state = mngr.restore(step, args=ocp.args.StandardRestore(read_as))
    except Exception as err:  # a file cut short or missing
        raise _Damaged(f"it does not read ({type(err).__name__}: {str(err).splitlines()[0][:120]})")
    if content_digest(state) != expected:
        raise _Damaged("its content differs from the digest written with it")
    # Buffers of another capacity (a run resumed with more episodes, or written with a full allocation).
    return state if read_as is abstract else replay_resize.resize(state, abstract)


def set_aside(mngr: ocp.CheckpointManager, steps) -> pathlib.Path:
    """Move damaged ``steps`` out of ``checkpoints/`` into ``corrupt_checkpoints/`` beside it (kept for a
    look, never restored), so that the run can write those episodes' checkpoints again."""
    src = pathlib.Path(mngr.directory)
    dst = src.parent / "corrupt_checkpoints"
    dst.mkdir(exist_ok=True)
    for step in steps:
        target, n = dst / str(step), 1
        while target.exists():
            target, n = dst / f"{step}-{n}", n + 1
        os.replace(src / str(step), target)
    mngr.reload()
    return dst


def discard_newer(mngr: ocp.CheckpointManager, step: int) -> list:
    """Delete the checkpoints after ``step`` (a run resumed at an older one writes them again); returns them."""
    newer = [s for s in sorted(mngr.all_steps()) if s > step]
    for s in newer:
        mngr.delete(s)
    mngr.reload()
    return newer


def restore(mngr: ocp.CheckpointManager, template, at: Optional[int] = None, report=None):
    """(episode, state) of the newest intact checkpoint (or the one at ``at``, 0 for none; a damaged one
    there is refused), verified against its content digest; (0, None) when the folder holds none. A damaged newer
    step is reported in one line through ``report`` and set aside (:func:`set_aside`); an older one is
    tried instead. ConfigError when every step was written by another config, or none is intact."""
    held = sorted(mngr.all_steps(), reverse=True)
    if at == 0:  # from the start (the lockstep grid's runs with no checkpoint in common)
        return 0, None
    if at is not None and at not in held:
        raise ConfigError(f"{mngr.directory} holds no checkpoint at episode {at} (it holds {sorted(held)})")
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, template)
    damaged, mismatched = {}, []
    for step in [at] if at is not None else held:
        try:
            state = _restore_step(mngr, step, abstract)
        except ConfigError as err:
            mismatched.append(err)
            continue
        except _Damaged as err:
            damaged[step] = str(err)
            continue
        if damaged:
            where = set_aside(mngr, damaged)
            for s, why in damaged.items():
                (report or print)(f"checkpoint {s} is damaged ({why}): moved to {where}/, using episode {step}")
        return step, state
    if mismatched and not damaged:
        raise mismatched[0]
    if not held:
        return 0, None
    failed = "; ".join(f"{s}: {why}" for s, why in damaged.items()) or str(mismatched[0])
    raise ConfigError(f"{mngr.directory} holds no intact checkpoint to resume from ({failed})")


def check_matches(mngr: ocp.CheckpointManager, step: int, abstract, meta=None):
    """Refuse a checkpoint whose arrays differ from the run's (``abstract``: shapes and dtypes) by
    name, before reading any: a restore that fails midway leaves orbax's read coroutines
    unawaited, and its error names a TensorStore spec rather than the field. Returns the shapes to
    read it as: ``abstract`` itself, or with the checkpoint's capacity where only a ring buffer's or
    a sum-tree's differs (netm_jax/replay/resize.py resizes them after the read)."""
    meta = mngr.item_metadata(step) if meta is None else meta
    if meta is None:  # no metadata on disk to compare: the restore's own error stands
        return abstract
    held = ocp.tree.to_flat_dict(getattr(meta, "tree", meta))
    want = ocp.tree.to_flat_dict(abstract)
    may_resize = ocp.tree.to_flat_dict(replay_resize.resizable(abstract))
    where = f"checkpoint {mngr.directory}/{step} does not match this run's config"
    for name in sorted(set(held) ^ set(want)):
        side = "only the checkpoint" if name in held else "only this run's config"
        raise ConfigError(f"{where}: {'.'.join(name)} is in {side} (another replay, algo or config structure)")
    read_as = {}
    for name in sorted(want):
        h, w = held[name], want[name]
        if tuple(h.shape) == tuple(w.shape) and h.dtype == w.dtype:
            continue
        if may_resize.get(name) and h.dtype == w.dtype and len(h.shape) == len(w.shape):
            read_as[name] = jax.ShapeDtypeStruct(tuple(h.shape), w.dtype, sharding=getattr(w, "sharding", None))
            continue
        raise ConfigError(
            f"{where}: {'.'.join(name)} is {h.dtype}{list(h.shape)} in the checkpoint, "
            f"{w.dtype}{list(w.shape)} for this config (a capacity, seed count or size differs)"
        )
    return ocp.tree.from_flat_dict({**want, **read_as}, target=abstract) if read_as else abstract


def steps(run_dir: pathlib.Path) -> list:
    """The episodes a run folder holds complete checkpoints at, oldest first."""
    if not (run_dir / "checkpoints").is_dir():
        return []
    mngr = manager(run_dir, 1_000_000, cleanup=False)  # a reader: another process may be writing a step now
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
