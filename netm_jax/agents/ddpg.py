"""DDPG (Lillicrap et al. 2016): deterministic tanh actor, one critic, target networks.

    critic:  y = r + gamma (1 - terminal) Q'(s', mu'(s'))     L_Q  = mean(w (Q(s, a) - y)^2)
    actor:   L_mu = -mean(Q(s, mu(s)))
    targets: theta' <- tau theta + (1 - tau) theta'

``w`` are per-sample importance weights (ones for uniform replay). Actions are normalised to
[-1, 1] inside; ``act`` returns them in the environment's units.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from netm_jax.agents.base import ActionScale, Transition, actor_adam_step, soft_update, weighted_mse
from netm_jax.agents.config import AgentConfig
from netm_jax.agents.networks import Critic, DeterministicActor


@struct.dataclass
class DDPGState:
    actor_params: Any
    critic_params: Any
    target_actor_params: Any
    target_critic_params: Any
    actor_opt: Any
    critic_opt: Any
    scale: ActionScale
    steps: jax.Array
    config: AgentConfig = struct.field(pytree_node=False)


def _nets(cfg: AgentConfig, action_size: int):
    return DeterministicActor(cfg.hidden, action_size), Critic(cfg.hidden)


def _optimisers(cfg: AgentConfig):
    return optax.adam(cfg.actor_lr), optax.adam(cfg.critic_lr)


def init(key, obs_size: int, action_size: int, config: AgentConfig, action_low=None, action_high=None) -> DDPGState:
    actor, critic = _nets(config, action_size)
    k_a, k_c = jax.random.split(key)
    obs, act = jnp.zeros((1, obs_size)), jnp.zeros((1, action_size))
    actor_params = actor.init(k_a, obs)
    critic_params = critic.init(k_c, obs, act)
    opt_a, opt_c = _optimisers(config)
    return DDPGState(
        actor_params=actor_params,
        critic_params=critic_params,
        target_actor_params=actor_params,
        target_critic_params=critic_params,
        actor_opt=opt_a.init(actor_params),
        critic_opt=opt_c.init(critic_params),
        scale=ActionScale.from_box(action_low, action_high, action_size),
        steps=jnp.zeros((), jnp.int32),
        config=config,
    )


def act(state: DDPGState, obs, key, explore: bool | jax.Array = True):
    actor, _ = _nets(state.config, state.scale.half.shape[-1])
    a = actor.apply(state.actor_params, obs)
    noise = state.config.exploration_noise * jax.random.normal(key, a.shape)
    a = jnp.clip(jnp.where(explore, a + noise, a), -1.0, 1.0)
    return state.scale.to_env(a)


def losses(state: DDPGState, actor_params, critic_params, batch: Transition, weights):
    """(critic loss, actor loss, td errors) at the given parameters; used by update and tests."""
    cfg = state.config
    actor, critic = _nets(cfg, state.scale.half.shape[-1])
    a = state.scale.to_unit(batch.action)
    next_a = actor.apply(state.target_actor_params, batch.next_obs)
    y = batch.reward + cfg.gamma * (1.0 - batch.terminal) * critic.apply(
        state.target_critic_params, batch.next_obs, next_a
    )
    y = jax.lax.stop_gradient(y)
    q = critic.apply(critic_params, batch.obs, a)
    critic_loss = weighted_mse(q, y, weights)
    actor_loss = -jnp.mean(critic.apply(critic_params, batch.obs, actor.apply(actor_params, batch.obs)))
    return critic_loss, actor_loss, y - q


def update(state: DDPGState, batch: Transition, weights=None):
    cfg = state.config
    weights = jnp.ones_like(batch.reward) if weights is None else weights
    opt_a, opt_c = _optimisers(cfg)

    def critic_objective(cp):
        c_loss, _, td = losses(state, state.actor_params, cp, batch, weights)
        return c_loss, td

    (critic_loss, td), c_grads = jax.value_and_grad(critic_objective, has_aux=True)(state.critic_params)
    c_updates, critic_opt = opt_c.update(c_grads, state.critic_opt, state.critic_params)
    critic_params = optax.apply_updates(state.critic_params, c_updates)

    def actor_objective(ap):
        return losses(state, ap, critic_params, batch, weights)[1]

    actor_loss, a_grads = jax.value_and_grad(actor_objective)(state.actor_params)
    a_updates, actor_opt = opt_a.update(a_grads, state.actor_opt, state.actor_params)
    actor_params = optax.apply_updates(state.actor_params, a_updates)
    state = state.replace(
        actor_params=actor_params,
        critic_params=critic_params,
        target_actor_params=soft_update(state.target_actor_params, actor_params, cfg.tau),
        target_critic_params=soft_update(state.target_critic_params, critic_params, cfg.tau),
        actor_opt=actor_opt,
        critic_opt=critic_opt,
        steps=state.steps + 1,
    )
    info = {"critic_loss": critic_loss, "actor_loss": actor_loss, "td_error": td, "temperature": jnp.zeros(())}
    return state, info


def bc_loss(state: DDPGState, actor_params, obs, action):
    """Behaviour cloning: mean squared error between the actor's action and the demonstrated one
    (both in the normalised box)."""
    actor, _ = _nets(state.config, state.scale.half.shape[-1])
    return jnp.mean((actor.apply(actor_params, obs) - state.scale.to_unit(action)) ** 2)


def behaviour_clone(state: DDPGState, obs, action, lr: float | None = None):
    """One Adam step of the actor on :func:`bc_loss` (the GAIL generator's warm start); the
    target actor follows, so the first critic targets use the cloned policy."""
    lr = state.config.actor_lr if lr is None else lr
    actor_params, actor_opt, loss = actor_adam_step(state, lambda p: bc_loss(state, p, obs, action), lr)
    return state.replace(actor_params=actor_params, target_actor_params=actor_params, actor_opt=actor_opt), loss
