"""A sum-tree over fixed-capacity priorities, in pure JAX (proportional prioritised replay).

Layout: ``nodes`` has 2P entries for P = the next power of two >= capacity; leaf i lives at
P + i, node k's children at 2k and 2k + 1, the root (the total) at 1; padding leaves are 0.

Float32 sum-trees that apply *deltas* up the path drift (flashbax's known issue): every update
adds rounding error to every ancestor and it never goes away. Here each ancestor of an updated
leaf is *recomputed* as the sum of its two children, so every node always equals the same
pairwise sum a fresh build would give: after any number of updates the tree is bitwise the tree
built from its leaves (tested after 10^6 updates).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class SumTree:
    nodes: jax.Array  # (2P,) float32

    @property
    def leaves_start(self) -> int:
        return self.nodes.shape[0] // 2

    @property
    def total(self):
        return self.nodes[1]


def _pow2(capacity: int) -> int:
    return 1 << max(0, (capacity - 1).bit_length())


def init(capacity: int) -> SumTree:
    return SumTree(nodes=jnp.zeros((2 * _pow2(capacity),), jnp.float32))


def depth(tree: SumTree) -> int:
    return tree.leaves_start.bit_length() - 1


def build(leaves) -> SumTree:
    """The tree of the given leaf priorities (padded to a power of two), level by level."""
    p = _pow2(leaves.shape[0])
    level = jnp.zeros((p,), jnp.float32).at[: leaves.shape[0]].set(leaves)
    levels = [level]
    while level.shape[0] > 1:
        level = level[0::2] + level[1::2]
        levels.append(level)
    nodes = jnp.concatenate([jnp.zeros((1,), jnp.float32)] + levels[::-1])
    return SumTree(nodes=nodes)


def leaves(tree: SumTree, size: int | None = None):
    out = tree.nodes[tree.leaves_start :]
    return out if size is None else out[:size]


def update(tree: SumTree, idx, values) -> SumTree:
    """Set leaves ``idx`` to ``values`` and recompute their ancestors from their children."""
    p = tree.leaves_start
    node = p + idx
    nodes = tree.nodes.at[node].set(values.astype(jnp.float32))
    for _ in range(depth(tree)):
        node = node // 2
        nodes = nodes.at[node].set(nodes[2 * node] + nodes[2 * node + 1])
    return SumTree(nodes=nodes)


def find(tree: SumTree, mass):
    """Leaf index whose cumulative-priority interval holds ``mass`` (any shape), by descent."""
    node = jnp.ones(mass.shape, jnp.int32)
    for _ in range(depth(tree)):
        left = 2 * node
        left_sum = tree.nodes[left]
        go_right = mass >= left_sum
        mass = jnp.where(go_right, mass - left_sum, mass)
        node = jnp.where(go_right, left + 1, left)
    return node - tree.leaves_start


def sample_stratified(tree: SumTree, key, batch_size: int, size):
    """One draw from each of ``batch_size`` equal slices of the total mass (stratified).

    Indices are clipped to ``size - 1`` and a zero-priority leaf reached through rounding is
    replaced by its stratum's nearest non-empty neighbour on the left (``find`` on a slightly
    smaller mass), so only held items are ever returned.
    """
    total = tree.total
    u = (jnp.arange(batch_size) + jax.random.uniform(key, (batch_size,))) / batch_size
    mass = jnp.minimum(u * total, total * (1.0 - 1e-7))
    idx = jnp.clip(find(tree, mass), 0, jnp.maximum(size - 1, 0))
    bad = tree.nodes[tree.leaves_start + idx] <= 0.0
    idx_left = jnp.clip(find(tree, jnp.maximum(mass - 1e-6 * total, 0.0)), 0, jnp.maximum(size - 1, 0))
    return jnp.where(bad, idx_left, idx)
