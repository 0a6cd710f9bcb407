"""Uniform replay (the paper's "original DRL"): one ring buffer, every item equally likely."""

from __future__ import annotations

import jax.numpy as jnp

from netm_jax.replay import ring_buffer
from netm_jax.replay.base import ReplayMechanism


def make(capacity: int) -> ReplayMechanism:
    def init(example, agent_index=0):
        return ring_buffer.init(capacity, example)

    def sample(buf, key, batch_size):
        batch, idx = ring_buffer.sample(buf, key, batch_size)
        return buf, batch, jnp.ones((batch_size,), jnp.float32), idx

    return ReplayMechanism(
        name="uniform",
        init=init,
        add_step=ring_buffer.add,
        end_episode=lambda buf, episode: buf,
        sample=sample,
        after_update=lambda buf, sample_info, update_info, valid: buf,
        stats=lambda buf: {"replay_size": buf.size},
    )
