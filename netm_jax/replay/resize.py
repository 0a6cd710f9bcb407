"""A restored state's buffers resized to this config's: ring buffers and sum-trees of another capacity.

A buffer allocates at most what its run can store (``TrainConfig.replay_allocated``), so its capacity
follows the run's length: a run resumed with more episodes needs larger buffers than its checkpoint
holds, and a checkpoint written with a full allocation (a capacity over what the run stores) holds
larger ones than the run now allocates. Neither buffer has ever overwritten an item (it holds at most
what the run stored, within the smaller capacity), so resizing keeps every item where it is and only
adds or drops unused slots: a ring buffer's data is padded or cut on its capacity axis and its write
position is its size; a sum-tree is rebuilt from its leaves, every node the pairwise sum a tree of that
size computes. The run then goes on bitwise as with either capacity (tests/test_replay_cap.py).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from netm_jax.replay import sum_tree
from netm_jax.replay.ring_buffer import RingBuffer
from netm_jax.replay.sum_tree import SumTree
from netm_jax.validation import ConfigError


def _is_buffer(x) -> bool:
    return isinstance(x, (RingBuffer, SumTree))


def resizable(tree):
    """``tree``'s structure with True at every leaf :func:`resize` may change (ring-buffer data, sum-tree nodes)."""

    def mark(x):
        if isinstance(x, RingBuffer):
            return x.replace(data=jax.tree.map(lambda _: True, x.data), insert=False, size=False)
        if isinstance(x, SumTree):
            return x.replace(nodes=True)
        return False

    return jax.tree.map(mark, tree, is_leaf=_is_buffer)


def _resize_ring(buf: RingBuffer, target: RingBuffer) -> RingBuffer:
    axis = np.ndim(buf.size)  # leading axes: the seeds (vmapped states)
    old = jax.tree.leaves(buf.data)[0].shape[axis]
    new = jax.tree.leaves(target.data)[0].shape[axis]
    if old == new:
        return buf
    held = int(np.max(np.asarray(buf.size)))
    if held > new:
        raise ConfigError(
            f"the checkpoint's replay holds {held} transitions, more than this config's buffers of {new} "
            "(a smaller replay.capacity than the run was written with)"
        )

    def fit(d):
        if new < old:
            return jax.lax.slice_in_dim(d, 0, new, axis=axis)
        pad = [(0, 0)] * d.ndim
        pad[axis] = (0, new - old)
        return jnp.pad(d, pad)

    # Nothing was ever overwritten (held <= both capacities): the next write goes after the last item.
    return buf.replace(data=jax.tree.map(fit, buf.data), insert=jnp.asarray(buf.size) % new)


def _resize_tree(tree: SumTree, target: SumTree) -> SumTree:
    old, new = tree.nodes.shape[-1] // 2, target.nodes.shape[-1] // 2
    if old == new:
        return tree
    batch = tree.nodes.shape[:-1]
    leaves = tree.nodes[..., old:].reshape((-1, old))
    if new < old and bool(jnp.any(leaves[:, new:] != 0)):
        raise ConfigError(f"the checkpoint's sum-tree holds priorities beyond this config's {new} leaves")
    leaves = leaves[:, :new] if new < old else jnp.pad(leaves, ((0, 0), (0, new - old)))
    nodes = jax.vmap(lambda x: sum_tree.build(x).nodes)(leaves)
    return SumTree(nodes=nodes.reshape(batch + (2 * new,)))


def resize(state, target):
    """``state`` with every ring buffer and sum-tree resized to ``target``'s (a state or its abstract
    shapes, the same structure); ConfigError where a buffer holds more than the new one can."""

    def one(x, t):
        if isinstance(x, RingBuffer):
            return _resize_ring(x, t)
        if isinstance(x, SumTree):
            return _resize_tree(x, t)
        return x

    return jax.tree.map(one, state, target, is_leaf=_is_buffer)
