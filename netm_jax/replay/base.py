"""The interface every replay mechanism implements: five pure functions over its own state.

The training loop knows nothing else about replay, so uniform replay, PER, NTM and NETM plug in
without a branch in the loop:

    init(example_transition, agent_index=0)       -> state       # agent_index: the agent's place among
                                                  # those vmapped together (PER's alpha sweep)
    add_step(state, transitions)                  -> state       # one env step, leading axis = num_envs
    end_episode(state, episode)                   -> state       # EpisodeEnd: success flags, returns, ...
    sample(state, key, batch_size)                -> (state, batch, weights, sample_info)
    after_update(state, sample_info, update_info, valid) -> state  # e.g. PER writes new priorities;
                                                  # valid False: the update was discarded (warm-up)
    stats(state)                                  -> dict of scalars logged per episode; must hold
                                                  # "replay_size" (transitions a batch can draw from:
                                                  # the loop does not update while it is 0)
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
from flax import struct


@struct.dataclass
class EpisodeEnd:
    """What a mechanism may use at the end of an episode (leading axis = num_envs)."""

    success: jax.Array
    episode_return: jax.Array
    actor_loss: jax.Array  # mean policy loss over the episode's updates


class ReplayMechanism(NamedTuple):
    name: str
    init: Callable[..., Any]
    add_step: Callable[[Any, Any], Any]
    end_episode: Callable[[Any, EpisodeEnd], Any]
    sample: Callable[[Any, jax.Array, int], tuple]
    after_update: Callable[[Any, Any, dict, jax.Array], Any]
    stats: Callable[[Any], dict]
