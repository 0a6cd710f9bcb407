"""The GAIL generator: its agent, its behaviour-cloned warm start, and one episode of play.

The generator is an agent of its own (``GailConfig.generator_algo``, SAC by default, whatever the
learner's algorithm) with the learner's networks. It starts as a behaviour clone of the
demonstrations (:func:`warm_start`). In an episode (:func:`make_episode`) it plays ``num_envs`` MJX
environments at once; every step its transitions enter its own replay buffer and it takes
``generator_updates_per_step`` updates on batches whose reward is the discriminator's,
r = -log(1 - D(s, a)), computed at sampling time from the current D (off-policy GAIL, as in
Discriminator-Actor-Critic). Two things keep a critic fitted to D's moving reward from undoing the
warm start: the actor is held at its cloned values for ``generator_actor_delay`` updates, and once
released each update is followed by one behaviour-cloning step on the demonstrations (the anchor,
the alternating form of TD3+BC's actor loss), on an Adam state of its own.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from netm_jax.agents.base import Transition, adam_step
from netm_jax.agents.config import AgentConfig
from netm_jax.gail import discriminator
from netm_jax.gail.config import GailConfig
from netm_jax.replay import ring_buffer

# The agent-state fields the actor delay holds fixed (those an agent has).
ACTOR_FIELDS = ("actor_params", "actor_opt", "target_actor_params", "log_alpha", "alpha_opt")


def agent_config(cfg: GailConfig, learner: AgentConfig) -> AgentConfig:
    """The generator's agent: its own algorithm, actor step size and temperature; the learner's networks."""
    return dataclasses.replace(
        learner, algo=cfg.generator_algo, actor_lr=cfg.generator_actor_lr, init_alpha=cfg.generator_init_alpha
    )


def demo_batch(demos, key, n: int):
    """``n`` random training transitions of one agent's demonstrations (a ``GroupDemos`` without its group axis)."""
    idx = jax.random.randint(key, (n,), 0, demos.train_n)
    return demos.train_obs[idx], demos.train_act[idx]


def warm_start(cfg: GailConfig, agent, agent_cfg: AgentConfig, k_init, k_bc, demos, env_cfg):
    """(the generator's agent state, made from ``k_init``, after ``bc_steps`` behaviour-cloning steps on
    ``demos`` drawn with ``k_bc``; the last BC loss)."""
    low, high = jnp.asarray(env_cfg.action_low), jnp.asarray(env_cfg.action_high)
    generator = agent.init(k_init, env_cfg.observation_size, env_cfg.action_size, agent_cfg, low, high)

    def bc(g, k):
        return agent.behaviour_clone(g, *demo_batch(demos, k, cfg.bc_batch_size), cfg.bc_lr)

    generator, losses = jax.lax.scan(bc, generator, jax.random.split(k_bc, cfg.bc_steps))
    return generator, losses[-1] if cfg.bc_steps else jnp.zeros(())


def _make_update(cfg: GailConfig, agent, batch_size: int):
    """``update((generator, anchor_opt), key, gs, buffer) -> (generator, anchor_opt)``: one generator update on
    D's reward, then the anchor's BC step; the actor fields held while within the actor delay."""

    def update(carry, key, gs, buffer):
        g, anchor_opt = carry
        k_batch, k_demo = jax.random.split(key)
        batch, _ = ring_buffer.sample(buffer, k_batch, batch_size)
        batch = batch.replace(reward=discriminator.reward(gs.disc, batch.obs, batch.action))
        new = agent.update(g, batch)[0]
        new_opt = anchor_opt
        if cfg.generator_bc_lr > 0:
            d_obs, d_act = demo_batch(gs.demos, k_demo, cfg.bc_batch_size)

            def bc_loss(params):
                return agent.bc_loss(new, params, d_obs, d_act)

            params, new_opt, _ = adam_step(new.actor_params, anchor_opt, bc_loss, cfg.generator_bc_lr)
            new = new.replace(actor_params=params)
        hold = new.steps <= cfg.generator_actor_delay

        def keep(old, fresh):
            return jax.tree.map(lambda a, b: jnp.where(hold, a, b), old, fresh)

        held = {f: keep(getattr(g, f), getattr(new, f)) for f in ACTOR_FIELDS if hasattr(g, f)}
        return new.replace(**held), keep(anchor_opt, new_opt)

    return update


def make_episode(cfg: GailConfig, agent, env, batch_size: int, dynamic_flags=None):
    """``episode(gs, key) -> (gs, transitions (E, T, ...), success (E,))``: one episode of the generator in
    ``num_envs`` envs, learning on D's reward as it goes. ``dynamic_flags``: each group's scenario flag
    under a scenario sweep (the generator plays its group's scenario), else None."""
    update = _make_update(cfg, agent, batch_size)
    length = env.cfg.episode_length

    def episode(gs, key):
        k_reset, k_steps = jax.random.split(key)
        if dynamic_flags is None:
            reset = env.reset
        else:

            def reset(k):
                return env.reset(k, dynamic_flags[gs.group])

        env_state = jax.vmap(reset)(jax.random.split(k_reset, cfg.num_envs))

        def step(carry, k):
            gs, es = carry
            k_act, k_up = jax.random.split(k)
            action = agent.act(gs.generator, es.obs, k_act, True)
            nxt = jax.vmap(env.step)(es, action)
            tr = Transition(es.obs, action, nxt.reward, nxt.obs, jnp.zeros_like(nxt.reward))
            buf = ring_buffer.add(gs.gen_buffer, tr)
            carry = (gs.generator, gs.anchor_opt)
            keys = jax.random.split(k_up, cfg.generator_updates_per_step)
            (generator, anchor_opt), _ = jax.lax.scan(lambda c, ku: (update(c, ku, gs, buf), None), carry, keys)
            return (gs.replace(generator=generator, anchor_opt=anchor_opt, gen_buffer=buf), nxt), tr

        (gs, final), trs = jax.lax.scan(step, (gs, env_state), jax.random.split(k_steps, length))
        # (T, E, ...) -> (E, T, ...): each environment's episode in order.
        trs = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), trs)
        return gs, trs, final.metrics["success"] > 0.5

    return episode


__all__ = ["ACTOR_FIELDS", "agent_config", "demo_batch", "warm_start", "make_episode"]
