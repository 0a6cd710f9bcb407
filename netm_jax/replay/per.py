"""Proportional prioritised experience replay (Schaul et al. 2016) over :mod:`sum_tree`.

- new transitions enter at the highest priority seen so far (so each is replayed at least once);
- sampling is stratified over the total priority; P(i) = p_i / sum_j p_j with p_i = (|delta_i| + eps)^alpha;
- importance weights w_i = (N P(i))^-beta, normalised by the batch's max, with beta annealed
  linearly from ``beta`` to 1 over the run's updates;
- after each update the sampled items' priorities become (|TD error| + eps)^alpha, unless the
  update was discarded (warm-up), when they are left alone.

alpha lives in the state, so that agents vmapped side by side can run different alphas (the
paper's sweep as one program: ``alphas`` holds each group's value, groups of ``group_size`` agents).
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
from flax import struct

from netm_jax.replay import ring_buffer, sum_tree
from netm_jax.replay.base import ReplayMechanism


@struct.dataclass
class PERState:
    buffer: ring_buffer.RingBuffer
    tree: sum_tree.SumTree
    max_priority: jax.Array  # max (|delta| + eps) seen, before the alpha exponent
    samples: jax.Array  # int32 batches drawn (drives the beta schedule)
    alpha: jax.Array  # this agent's priority exponent


def importance_weights(probs, size, beta):
    w = (size * probs) ** (-beta)
    return w / jnp.max(w)


def beta_at(beta0: float, samples, total_samples: int):
    return beta0 + (1.0 - beta0) * jnp.minimum(1.0, samples / max(total_samples, 1))


def make(
    capacity: int,
    alpha: float,
    beta: float,
    eps: float,
    total_samples: int,
    alphas: Sequence[float] = (),
    group_size: int = 1,
) -> ReplayMechanism:
    """``alphas`` (optional, one per group): agent i runs ``alphas[i // group_size]`` instead of ``alpha``."""
    table = jnp.asarray(tuple(alphas) or (alpha,), jnp.float32)

    def init(example, agent_index=0):
        one = jnp.ones((), jnp.float32)
        a = table[jnp.asarray(agent_index) // group_size] if len(table) > 1 else table[0]
        return PERState(ring_buffer.init(capacity, example), sum_tree.init(capacity), one, jnp.zeros((), jnp.int32), a)

    def add_step(s: PERState, items):
        n = jax.tree.leaves(items)[0].shape[0]
        idx = (s.buffer.insert + jnp.arange(n)) % capacity
        tree = sum_tree.update(s.tree, idx, jnp.full((n,), s.max_priority**s.alpha))
        return s.replace(buffer=ring_buffer.add(s.buffer, items), tree=tree)

    def sample(s: PERState, key, batch_size: int):
        idx = sum_tree.sample_stratified(s.tree, key, batch_size, s.buffer.size)
        probs = s.tree.nodes[s.tree.leaves_start + idx] / jnp.maximum(s.tree.total, 1e-30)
        w = importance_weights(
            jnp.maximum(probs, 1e-30), jnp.maximum(s.buffer.size, 1), beta_at(beta, s.samples, total_samples)
        )
        return s.replace(samples=s.samples + 1), ring_buffer.gather(s.buffer, idx), w, idx

    def after_update(s: PERState, idx, info, valid):
        raw = jnp.abs(info["td_error"]) + eps
        old = s.tree.nodes[s.tree.leaves_start + idx]
        tree = sum_tree.update(s.tree, idx, jnp.where(valid, raw**s.alpha, old))
        max_p = jnp.where(valid, jnp.maximum(s.max_priority, jnp.max(raw)), s.max_priority)
        return s.replace(tree=tree, max_priority=max_p)

    def stats(s: PERState):
        return {
            "replay_size": s.buffer.size,
            "per_beta": beta_at(beta, s.samples, total_samples),
            "per_max_priority": s.max_priority,
            "per_alpha": s.alpha,
        }

    return ReplayMechanism("per", init, add_step, lambda s, episode: s, sample, after_update, stats)
