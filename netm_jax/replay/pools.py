"""Episode cache, success/failure/expert pools, and the pool-weighted batch sampler (NTM, NETM).

The environment's transitions wait in a per-environment episode cache (capacity = the episode
length, 100). When the episode ends, the whole episode goes to the success pool or to the
failure pool by the one success definition (:func:`netm_jax.metrics.is_success`). NETM adds the
expert pool M_e (FIFO, 10,000), filled from outside (the GAIL pipeline) with ``add_episode``.

A batch of N draws, per slot, a pool index from Categorical(alpha) (pools without data masked
out, the rest renormalised), then an index uniformly inside that pool. Fixed shapes: the batch
is gathered from every pool and each slot picks its pool's row.
"""

from __future__ import annotations

from typing import Any, Sequence

import jax
import jax.numpy as jnp
from flax import struct

from netm_jax.replay import ring_buffer


@struct.dataclass
class EpisodeCache:
    data: Any  # pytree, every leaf (num_envs, episode_length, ...)
    t: jax.Array  # int32 next step to write


def cache_init(num_envs: int, length: int, example) -> EpisodeCache:
    data = jax.tree.map(lambda x: jnp.zeros((num_envs, length) + jnp.shape(x), jnp.asarray(x).dtype), example)
    return EpisodeCache(data=data, t=jnp.zeros((), jnp.int32))


def cache_add(cache: EpisodeCache, items) -> EpisodeCache:
    """``items``: one step of every environment, leading axis num_envs."""
    data = jax.tree.map(lambda d, x: d.at[:, cache.t].set(x), cache.data, items)
    return EpisodeCache(data=data, t=cache.t + 1)


def route_episode(cache: EpisodeCache, success, success_pool, failure_pool):
    """Move each environment's whole cached episode to the success or failure pool; empty the cache.

    ``success``: (num_envs,) bool. Only the ``t`` steps written this episode are moved.
    """
    n_envs, length = jax.tree.leaves(cache.data)[0].shape[:2]
    flat = jax.tree.map(lambda d: d.reshape((n_envs * length,) + d.shape[2:]), cache.data)
    written = jnp.broadcast_to(jnp.arange(length)[None] < cache.t, (n_envs, length))
    ok = jnp.broadcast_to(jnp.asarray(success, bool)[:, None], (n_envs, length))
    success_pool = ring_buffer.add_masked(success_pool, flat, (written & ok).reshape(-1))
    failure_pool = ring_buffer.add_masked(failure_pool, flat, (written & ~ok).reshape(-1))
    return cache.replace(t=jnp.zeros((), jnp.int32)), success_pool, failure_pool


def masked_weights(alpha, sizes):
    """alpha with empty pools set to 0 and the rest renormalised (uniform over non-empty if alpha
    puts no mass on them; all zeros if every pool is empty)."""
    has = sizes > 0
    w = jnp.where(has, alpha, 0.0)
    total = jnp.sum(w)
    fallback = has / jnp.maximum(jnp.sum(has), 1)
    return jnp.where(total > 0, w / jnp.where(total > 0, total, 1.0), fallback)


def sample_pools(pools: Sequence[ring_buffer.RingBuffer], weights, key, batch_size: int):
    """(batch, pool index per slot). ``weights``: masked pool probabilities, shape (K,)."""
    k_pool, k_idx = jax.random.split(key)
    logits = jnp.log(jnp.maximum(weights, 1e-30))
    choice = jax.random.categorical(k_pool, logits, shape=(batch_size,))
    keys = jax.random.split(k_idx, len(pools))
    rows = [ring_buffer.sample(p, k, batch_size)[0] for p, k in zip(pools, keys)]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *rows)  # (K, B, ...)
    batch = jax.tree.map(lambda x: x[choice, jnp.arange(batch_size)], stacked)
    return batch, choice
