"""A fixed-capacity ring buffer over a pytree of arrays (flashbax-style: pure functions over state).

    buf = ring_buffer.init(capacity, example_transition)
    buf = ring_buffer.add(buf, transitions)          # leading axis = number of items added
    items, idx = ring_buffer.sample(buf, key, batch_size)

Jit-safe and fixed-shape: ``add`` writes at (insert + arange(n)) % capacity, overwriting the
oldest items once full; ``sample`` draws uniformly among the ``size`` items held. Sampling an
empty buffer returns item 0 (zeros) rather than failing: the training loop waits for its
warm-up before it uses samples, and under vmap a branch cannot be skipped anyway.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class RingBuffer:
    data: Any  # pytree, every leaf (capacity, ...)
    insert: jax.Array  # int32 next write position
    size: jax.Array  # int32 number of valid items

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.data)[0].shape[0]


def init(capacity: int, example: Any) -> RingBuffer:
    data = jax.tree.map(lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example)
    zero = jnp.zeros((), jnp.int32)
    return RingBuffer(data=data, insert=zero, size=zero)


def add(buf: RingBuffer, items: Any) -> RingBuffer:
    n = jax.tree.leaves(items)[0].shape[0]
    cap = buf.capacity
    # One more index, out of bounds and dropped: a scatter of a single item would become a
    # dynamic-update-slice, which XLA's CPU fusion duplicates into the sample's gather later in the
    # same program, and the buffer then has to be copied (twice, for reward, next_obs and terminal:
    # 72.5 -> 4.5 ms a learner call at capacity 1e6, one seed, 2-core CPU). tests/test_train.py checks
    # the one-seed program has no such copy.
    idx = jnp.concatenate([(buf.insert + jnp.arange(n)) % cap, jnp.array([cap], jnp.int32)])
    data = jax.tree.map(lambda d, x: d.at[idx].set(jnp.concatenate([x, x[:1]]), mode="drop"), buf.data, items)
    return RingBuffer(data=data, insert=(buf.insert + n) % cap, size=jnp.minimum(buf.size + n, cap))


def sample(buf: RingBuffer, key, batch_size: int):
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buf.size, 1))
    return gather(buf, idx), idx


def gather(buf: RingBuffer, idx):
    return jax.tree.map(lambda d: d[idx], buf.data)


def nbytes(capacity: int, example: Any) -> int:
    """Bytes the buffer's data will take, computed before allocating it."""
    return int(sum(capacity * jnp.asarray(x).size * jnp.asarray(x).dtype.itemsize for x in jax.tree.leaves(example)))


def add_masked(buf: RingBuffer, items: Any, mask) -> RingBuffer:
    """Add only the items where ``mask`` is True, in order, with fixed shapes.

    Item k goes to (insert + rank_k) % capacity, rank_k = its position among the kept items;
    dropped items are scattered out of bounds (``mode="drop"``). Used to route whole episodes to
    the success or failure pool and to append filtered expert episodes.
    """
    cap = buf.capacity
    mask = jnp.asarray(mask, bool)
    rank = jnp.cumsum(mask) - 1
    count = jnp.sum(mask).astype(jnp.int32)
    idx = jnp.where(mask, (buf.insert + rank) % cap, cap)
    data = jax.tree.map(lambda d, x: d.at[idx].set(x, mode="drop"), buf.data, items)
    return RingBuffer(data=data, insert=(buf.insert + count) % cap, size=jnp.minimum(buf.size + count, cap))
