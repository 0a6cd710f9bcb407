"""A run's episodes between two host boundaries: the chunk schedule, and the blocks a chunk runs as.

The host loop (:mod:`netm_jax.host_loop`, and the lockstep grid's) runs ``chunk_episodes`` episodes a
call or a few, then writes metrics, checks the numerical guard and the stops, and checkpoints. With
NETM's GAIL rounds during training (``gail.every`` > 0) a chunk is blocks of ``every`` learner
episodes, each followed by one round, the schedule of :func:`netm_jax.train.make_chunk` as separate
calls: one program for the episodes and one for the round compile faster than the two in one, and
the round's program is the pre-fill's.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from netm_jax.train_config import TrainConfig


def chunk_length(config: TrainConfig, every: int) -> int:
    """Episodes per chunk: ``chunk_episodes``, rounded up to a multiple of the GAIL schedule."""
    return config.chunk_episodes if not every else -(-config.chunk_episodes // every) * every


def next_chunk(config: TrainConfig, every: int, done: int) -> int:
    """The episodes of the chunk that starts at episode ``done``: a whole chunk, or what is left."""
    return min(chunk_length(config, every), config.episodes - done)


def block_length(n: int, every: int) -> int:
    """The episodes of :func:`run_blocks`' first call in a chunk of ``n``: ``every``, or all ``n`` without GAIL."""
    return min(every, n) if every else n


def run_blocks(episodes, rounds, ts, n: int, every: int):
    """``n`` episodes on the schedule of :func:`netm_jax.train.make_chunk`, as separate calls:
    ``episodes(ts, k)`` for blocks of ``every`` (all ``n`` at once without GAIL), each full block
    followed by ``rounds(ts, 1)``, one GAIL round. Returns (ts, metrics (seeds, n))."""
    ms = []
    while n > 0:
        k = block_length(n, every)
        ts, m = episodes(ts, k)
        ms.append(m)
        n -= k
        if every and k == every:
            ts, _ = rounds(ts, 1)
    return ts, (ms[0] if len(ms) == 1 else jax.tree.map(lambda *x: jnp.concatenate(x, axis=1), *ms))


def run_chunks(config: TrainConfig, episodes, rounds, every: int, on_chunk: Callable, ts, done: int, saw=None):
    """Episodes ``done`` to ``config.episodes`` in chunks of :func:`run_blocks`, ``on_chunk(done, n, ts,
    metrics)`` after each; stops early where it returns true. ``saw(metrics)``: told each chunk's
    metrics first (the CPU loop's keep schedule). Returns the final state."""
    while done < config.episodes:
        n = next_chunk(config, every, done)
        ts, metrics = run_blocks(episodes, rounds, ts, n, every)
        if saw is not None:
            saw(metrics)
        done += n
        if on_chunk(done, n, ts, metrics):
            break
    return ts
