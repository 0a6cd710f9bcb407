"""SAC (Haarnoja et al. 2018) with twin critics, target critics and a learned temperature.

With a = tanh(u), u ~ N(mu(s), sigma(s)) in the normalised box [-1, 1]^A:

    critic:      y = r + gamma (1 - terminal) (min_i Q'_i(s', a') - alpha log pi(a'|s')),  a' ~ pi(s')
                 (without the alpha log pi term where agent.backup_entropy is False)
                 L_Q = sum_i mean(w (Q_i(s, a) - y)^2)
    actor:       L_pi = mean(alpha log pi(a~|s) - min_i Q_i(s, a~)),  a~ ~ pi(s) (reparameterised)
    temperature: L_alpha = -mean(log alpha (log pi(a~|s) + H_target)),  H_target = -|A|
    targets:     theta'_i <- tau theta_i + (1 - tau) theta'_i

The target entropy is defined in the normalised space: in the environment's units
([-0.1, 0.1]^3) even a uniform policy has entropy 3 log 0.2 < -3, and alpha would grow forever.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from netm_jax.agents.base import ActionScale, Transition, actor_adam_step, soft_update, weighted_mse
from netm_jax.agents.config import AgentConfig
from netm_jax.agents.networks import Critic, GaussianActor
from netm_jax.validation import ConfigError


@struct.dataclass
class SACState:
    actor_params: Any
    critic_params: Any  # two critics, stacked on a leading axis
    target_critic_params: Any
    log_alpha: jax.Array
    actor_opt: Any
    critic_opt: Any
    alpha_opt: Any
    scale: ActionScale
    steps: jax.Array
    key: jax.Array  # for the update's action samples; split every update
    config: AgentConfig = struct.field(pytree_node=False)


def _nets(cfg: AgentConfig, action_size: int):
    return GaussianActor(cfg.hidden, action_size, cfg.log_std_min, cfg.log_std_max), Critic(cfg.hidden)


def _optimisers(cfg: AgentConfig):
    return optax.adam(cfg.actor_lr), optax.adam(cfg.critic_lr), optax.adam(cfg.alpha_lr)


def init(key, obs_size: int, action_size: int, config: AgentConfig, action_low=None, action_high=None) -> SACState:
    target_entropy(config, action_size)  # a target no policy reaches is refused here, before anything is built
    actor, critic = _nets(config, action_size)
    k_a, k_c, k_u = jax.random.split(key, 3)
    obs, act_ = jnp.zeros((1, obs_size)), jnp.zeros((1, action_size))
    actor_params = actor.init(k_a, obs)
    critic_params = jax.vmap(lambda k: critic.init(k, obs, act_))(jax.random.split(k_c, 2))
    log_alpha = jnp.log(jnp.asarray(config.init_alpha, jnp.float32))
    opt_a, opt_c, opt_t = _optimisers(config)
    return SACState(
        actor_params=actor_params,
        critic_params=critic_params,
        target_critic_params=critic_params,
        log_alpha=log_alpha,
        actor_opt=opt_a.init(actor_params),
        critic_opt=opt_c.init(critic_params),
        alpha_opt=opt_t.init(log_alpha),
        scale=ActionScale.from_box(action_low, action_high, action_size),
        steps=jnp.zeros((), jnp.int32),
        key=k_u,
        config=config,
    )


def _tanh_log_det(u):
    """log|d tanh(u)/du| = log(1 - tanh(u)^2), written stably (per component)."""
    return 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def sample_action(actor, params, obs, key):
    """Reparameterised tanh-Gaussian sample and its log-probability (normalised space)."""
    mean, log_std = actor.apply(params, obs)
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    a = jnp.tanh(u)
    log_normal = -0.5 * (((u - mean) / jnp.exp(log_std)) ** 2 + 2 * log_std + jnp.log(2 * jnp.pi))
    return a, jnp.sum(log_normal - _tanh_log_det(u), axis=-1)


def _q(critic, params, obs, a):
    """Both critics' values, shape (2, batch)."""
    return jax.vmap(lambda p: critic.apply(p, obs, a))(params)


def target_entropy(config: AgentConfig, action_size: int) -> float:
    """The temperature's entropy target in nats (normalised space): the config's, or -|A|. Above |A| log 2, the
    uniform distribution's entropy on [-1, 1]^|A|, no policy reaches it and alpha would grow without end: refused."""
    if config.target_entropy is None:
        return -float(action_size)
    if config.target_entropy > action_size * math.log(2.0):
        raise ConfigError(
            f"agent.target_entropy={config.target_entropy!r} is out of range: allowed at most "
            f"|A| log 2 = {action_size * math.log(2.0):.4f} for {action_size} action dimensions"
        )
    return float(config.target_entropy)


def temperature_loss(state: SACState, log_alpha, logp):
    """-mean(log alpha (log pi + H_target)), H_target = target_entropy(...); logp held fixed."""
    h_target = target_entropy(state.config, state.scale.half.shape[-1])
    return -jnp.mean(log_alpha * jax.lax.stop_gradient(logp + h_target))


def act(state: SACState, obs, key, explore: bool | jax.Array = True):
    actor, _ = _nets(state.config, state.scale.half.shape[-1])
    sampled, _ = sample_action(actor, state.actor_params, obs, key)
    greedy = jnp.tanh(actor.apply(state.actor_params, obs)[0])
    return state.scale.to_env(jnp.where(explore, sampled, greedy))


def losses(state: SACState, actor_params, critic_params, log_alpha, batch: Transition, weights, key):
    """(critic loss, actor loss, alpha loss, td errors, log pi) at the given parameters."""
    cfg = state.config
    actor, critic = _nets(cfg, state.scale.half.shape[-1])
    k_next, k_pi = jax.random.split(key)
    alpha = jnp.exp(log_alpha)
    next_a, next_logp = sample_action(actor, state.actor_params, batch.next_obs, k_next)
    next_q = jnp.min(_q(critic, state.target_critic_params, batch.next_obs, next_a), axis=0)
    entropy_backup = jax.lax.stop_gradient(alpha) * next_logp if cfg.backup_entropy else 0.0
    y = batch.reward + cfg.gamma * (1.0 - batch.terminal) * (next_q - entropy_backup)
    y = jax.lax.stop_gradient(y)
    q = _q(critic, critic_params, batch.obs, state.scale.to_unit(batch.action))
    critic_loss = weighted_mse(q[0], y, weights) + weighted_mse(q[1], y, weights)
    a_pi, logp = sample_action(actor, actor_params, batch.obs, k_pi)
    q_pi = jnp.min(_q(critic, jax.lax.stop_gradient(critic_params), batch.obs, a_pi), axis=0)
    actor_loss = jnp.mean(jax.lax.stop_gradient(alpha) * logp - q_pi)
    alpha_loss = temperature_loss(state, log_alpha, logp)
    td = y - 0.5 * (q[0] + q[1])
    return critic_loss, actor_loss, alpha_loss, td, logp


def update(state: SACState, batch: Transition, weights=None):
    cfg = state.config
    weights = jnp.ones_like(batch.reward) if weights is None else weights
    next_key, key = jax.random.split(state.key)
    opt_a, opt_c, opt_t = _optimisers(cfg)

    def critic_objective(cp):
        c, _, _, td, _ = losses(state, state.actor_params, cp, state.log_alpha, batch, weights, key)
        return c, td

    (critic_loss, td), c_grads = jax.value_and_grad(critic_objective, has_aux=True)(state.critic_params)
    c_up, critic_opt = opt_c.update(c_grads, state.critic_opt, state.critic_params)
    critic_params = optax.apply_updates(state.critic_params, c_up)

    def actor_objective(ap):
        _, a, _, _, logp = losses(state, ap, critic_params, state.log_alpha, batch, weights, key)
        return a, logp

    (actor_loss, logp), a_grads = jax.value_and_grad(actor_objective, has_aux=True)(state.actor_params)
    a_up, actor_opt = opt_a.update(a_grads, state.actor_opt, state.actor_params)
    actor_params = optax.apply_updates(state.actor_params, a_up)

    alpha_loss, t_grad = jax.value_and_grad(lambda la: temperature_loss(state, la, logp))(state.log_alpha)
    t_up, alpha_opt = opt_t.update(t_grad, state.alpha_opt, state.log_alpha)
    log_alpha = optax.apply_updates(state.log_alpha, t_up)

    state = state.replace(
        actor_params=actor_params,
        critic_params=critic_params,
        target_critic_params=soft_update(state.target_critic_params, critic_params, cfg.tau),
        log_alpha=log_alpha,
        actor_opt=actor_opt,
        critic_opt=critic_opt,
        alpha_opt=alpha_opt,
        steps=state.steps + 1,
        key=next_key,
    )
    info = {
        "critic_loss": critic_loss,
        "actor_loss": actor_loss,
        "alpha_loss": alpha_loss,
        "td_error": td,
        "temperature": jnp.exp(log_alpha),
        "entropy": -jnp.mean(logp),
    }
    return state, info


# Demonstrated actions at the box's edge would sit at atanh(+-1) = inf; clip them just inside.
BC_ACTION_LIMIT = 0.995
# The spread's likelihood shares the actor's trunk with the mean: weighted down so that it does
# not shape the features the mean needs (experiments/generator_warm_start.py, CPU: with 121
# demonstration episodes the clone succeeds in 85 % of episodes at 0.01, 10-25 % at 1).
BC_STD_WEIGHT = 0.01


def bc_loss(state: SACState, actor_params, obs, action):
    """Behaviour cloning: squared error of the greedy action tanh(mu(s)) to the demonstrated one,
    plus the negative log-likelihood of the demonstrated action in log sigma(s) alone (mu held
    fixed there). The likelihood on its own fits the mean poorly: it weighs each step by 1/sigma^2,
    and the demonstrations' many small hovering corrections then outweigh the few large reaching
    moves that decide success. The spread's term is weighted down (BC_STD_WEIGHT)."""
    actor, _ = _nets(state.config, state.scale.half.shape[-1])
    a = state.scale.to_unit(action)
    mean, log_std = actor.apply(actor_params, obs)
    mse = jnp.mean(jnp.sum((jnp.tanh(mean) - a) ** 2, axis=-1))
    u = jnp.arctanh(jnp.clip(a, -BC_ACTION_LIMIT, BC_ACTION_LIMIT))
    z = (u - jax.lax.stop_gradient(mean)) / jnp.exp(log_std)
    nll_std = jnp.mean(jnp.sum(0.5 * z**2 + log_std, axis=-1))
    return mse + BC_STD_WEIGHT * nll_std


def behaviour_clone(state: SACState, obs, action, lr: float | None = None):
    """One Adam step of the actor on :func:`bc_loss` (the GAIL generator's warm start)."""
    lr = state.config.actor_lr if lr is None else lr
    actor_params, actor_opt, loss = actor_adam_step(state, lambda p: bc_loss(state, p, obs, action), lr)
    return state.replace(actor_params=actor_params, actor_opt=actor_opt), loss
