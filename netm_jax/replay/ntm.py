"""NTM and NETM: episode-routed success/failure pools (+ the expert pool for NETM), sampled in
proportions alpha = softmax(f_w(reward, policy loss)) learned by a small network.

The paper trains w on J(w) = -R without saying how R reaches w. We read it as a score-function
(REINFORCE) update (docs/paper.md, docs/replay.md): the batch composition is *sampled* from alpha (each slot's pool
~ Categorical(alpha)), so the episode's compositions have log-probability
sum_k n_k log alpha_k, with n_k the slots drawn from pool k over the episode's updates. At the
episode's end, with return R and a running baseline b,

    loss(w) = -(R - b) * sum_k n_k log alpha_k(x; w) / sum_k n_k,   b <- d b + (1 - d) R

and one Adam step moves w to make compositions that preceded better-than-usual returns more
likely. The inputs x = (symlog R_prev, symlog policy_loss_prev) are those of the episode before,
fixed during an episode; alpha is therefore constant within an episode and the pools only
change at episode ends, so the log-probability above is exact. Pools without data get weight 0.
``prior="size"`` (docs/readings.md) adds log(pool size) to the logits: alpha_k is proportional to
size_k exp(f_w(x)_k), so the zero-initialised network starts as uniform replay over every stored transition.
"""

from __future__ import annotations

from typing import Any, Tuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from netm_jax.replay import pools, ring_buffer
from netm_jax.replay.base import EpisodeEnd, ReplayMechanism


class PoolWeightNet(nn.Module):
    """f_w: (reward, policy loss) -> logits over the pools; zero-initialised output = uniform start."""

    n_pools: int
    hidden: int = 16

    @nn.compact
    def __call__(self, x):
        x = nn.tanh(nn.Dense(self.hidden)(x))
        return nn.Dense(self.n_pools, kernel_init=nn.initializers.zeros)(x)


def symlog(x):
    return jnp.sign(x) * jnp.log1p(jnp.abs(x))


@struct.dataclass
class NTMState:
    cache: pools.EpisodeCache
    pools: Tuple[ring_buffer.RingBuffer, ...]  # NETM: (expert, success, failure); NTM: (success, failure)
    params: Any
    opt_state: Any
    inputs: jax.Array  # (2,) this episode's network inputs
    counts: jax.Array  # (K,) slots drawn from each pool this episode (kept updates only)
    baseline: jax.Array
    episodes: jax.Array  # int32 episodes seen (the baseline starts at the first return)
    last_weights: jax.Array  # (K,) masked sampling weights of the episode just ended
    last_share: jax.Array  # share of that episode's slots from high-reward pools (expert + success)


def _make_weight_update(weights_of, opt, k: int, high, learned: bool, baseline_decay: float):
    """``weight_update(state, episode return)``: one REINFORCE step on the episode's composition counts
    (none where the weights are fixed or nothing was drawn), the running baseline, the counts reset."""

    def weight_update(s: NTMState, ret):
        size = jnp.stack([p.size for p in s.pools])
        total = jnp.sum(s.counts)
        adv = jnp.where(s.episodes > 0, ret - s.baseline, 0.0)

        def loss(params):
            w = weights_of(params, s.inputs, size)
            logp = jnp.sum(s.counts * jnp.log(jnp.maximum(w, 1e-30))) / jnp.maximum(total, 1.0)
            return -adv * logp

        grads = jax.grad(loss)(s.params)
        updates, opt_state = opt.update(grads, s.opt_state, s.params)
        learn = (total > 0) & learned

        def keep(new, old):
            return jax.tree.map(lambda n, o: jnp.where(learn, n, o), new, old)

        params, opt_state = keep(optax.apply_updates(s.params, updates), s.params), keep(opt_state, s.opt_state)
        baseline = jnp.where(s.episodes > 0, baseline_decay * s.baseline + (1 - baseline_decay) * ret, ret)
        return s.replace(
            params=params,
            opt_state=opt_state,
            counts=jnp.zeros(k),
            baseline=baseline,
            episodes=s.episodes + 1,
            last_weights=weights_of(s.params, s.inputs, size),
            last_share=jnp.sum(s.counts * high) / jnp.maximum(total, 1.0),
        )

    return weight_update


def make(
    capacity: int,
    num_envs: int,
    episode_length: int,
    expert: bool,
    expert_capacity: int = 10_000,
    lr: float = 1e-3,
    hidden: int = 16,
    baseline_decay: float = 0.9,
    fixed_weights=None,
    prior: str = "uniform",
) -> ReplayMechanism:
    """``fixed_weights``: pool proportions held constant (the fixed-ratio ablation); w is then not learned.
    ``prior``: where the learned weights start, "uniform" or "size" (the module docstring)."""
    names = ("expert", "success", "failure") if expert else ("success", "failure")
    k = len(names)
    high = jnp.asarray([n in ("expert", "success") for n in names], jnp.float32)
    net = PoolWeightNet(k, hidden)
    opt = optax.adam(lr)

    fixed = None if fixed_weights is None else jnp.asarray(fixed_weights, jnp.float32) / sum(fixed_weights)

    def weights_of(params, inputs, size):
        """The sampling weights: alpha (fixed, or the network's with its prior), empty pools masked out."""
        if fixed is not None:
            alpha = fixed
        else:
            logits = net.apply(params, inputs)
            if prior == "size":
                logits = logits + jnp.log(jnp.maximum(size.astype(jnp.float32), 1.0))
            alpha = jax.nn.softmax(logits)
        return pools.masked_weights(alpha, size)

    def sizes(s: NTMState):
        return jnp.stack([p.size for p in s.pools])

    def init(example, agent_index=0):
        params = net.init(jax.random.PRNGKey(0), jnp.zeros(2))
        caps = (expert_capacity, capacity, capacity) if expert else (capacity, capacity)
        z = jnp.zeros(())
        return NTMState(
            cache=pools.cache_init(num_envs, episode_length, example),
            pools=tuple(ring_buffer.init(c, example) for c in caps),
            params=params,
            opt_state=opt.init(params),
            inputs=jnp.zeros(2),
            counts=jnp.zeros(k),
            baseline=z,
            episodes=jnp.zeros((), jnp.int32),
            # Strong-typed: a weak one retraces the chunk after its first call.
            last_weights=jnp.full((k,), 1.0 / k, jnp.float32),
            last_share=z,
        )

    def add_step(s: NTMState, items):
        return s.replace(cache=pools.cache_add(s.cache, items))

    def sample(s: NTMState, key, batch_size: int):
        w = weights_of(s.params, s.inputs, sizes(s))
        batch, choice = pools.sample_pools(s.pools, w, key, batch_size)
        return s, batch, jnp.ones((batch_size,), jnp.float32), choice

    def after_update(s: NTMState, choice, info, valid):
        drawn = jnp.sum(jax.nn.one_hot(choice, k), axis=0)
        return s.replace(counts=s.counts + jnp.where(valid, drawn, 0.0))

    weight_update = _make_weight_update(weights_of, opt, k, high, fixed is None, baseline_decay)

    def end_episode(s: NTMState, episode: EpisodeEnd):
        ret = jnp.mean(episode.episode_return)
        s = weight_update(s, ret)
        cache, *routed = pools.route_episode(s.cache, episode.success, s.pools[-2], s.pools[-1])
        new_pools = (s.pools[0], *routed) if expert else tuple(routed)
        inputs = jnp.stack([symlog(ret), symlog(jnp.mean(episode.actor_loss))])
        return s.replace(cache=cache, pools=new_pools, inputs=inputs)

    def stats(s: NTMState):
        out = {f"pool_{n}_size": p.size for n, p in zip(names, s.pools)}
        out.update({f"alpha_{n}": s.last_weights[i] for i, n in enumerate(names)})
        out["high_reward_share"] = s.last_share
        out["replay_size"] = jnp.sum(sizes(s))
        return out

    mech = ReplayMechanism("netm" if expert else "ntm", init, add_step, end_episode, sample, after_update, stats)
    return mech, weight_update


def add_expert_episode(s: NTMState, transitions, mask=None) -> NTMState:
    """Append externally produced successful transitions to the expert pool M_e (FIFO)."""
    n = jax.tree.leaves(transitions)[0].shape[0]
    mask = jnp.ones((n,), bool) if mask is None else mask
    return s.replace(pools=(ring_buffer.add_masked(s.pools[0], transitions, mask), *s.pools[1:]))
