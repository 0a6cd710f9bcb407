"""A scripted expert: move straight at the (moving) target, detour around cubes by a potential field.

A pure JAX policy ``obs -> action`` that reads only the observation, so it runs in the MJX env
under jit/vmap and is the demonstration source for GAIL. The observation layout is the env's
(:func:`netm_jax.envs.task.observe`): p_e, v_e, p_t - p_e, v_t - v_e, then the cubes' positions
and velocities relative to the end-effector, nearest first.

    attraction = gain * (p_t - p_e) + v_t * ctrl_dt           (feed-forward the target's motion)
    repulsion  = sum_o k * (1/s_o - 1/s0) / s_o^2 * (-u_o)     for cubes with clearance s_o < s0
    action     = clip(attraction + repulsion, action box)

where u_o is the unit vector from the end-effector to cube o and s_o its clearance (centre
distance minus the cube's bounding radius and the hand's radius). It only guards the hand; the
links behind it can still be swept into a cube, which the reported safe rate shows.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from netm_jax.envs.config import EnvConfig


@dataclasses.dataclass(frozen=True)
class ExpertConfig:
    gain: float = 1.0
    repulsion: float = 0.002
    influence: float = 0.12  # s0 (m): cubes farther than this (clearance) are ignored
    clearance_radius: float = 0.05 * 3**0.5 + 0.05  # cube bounding radius + hand radius (m)


def make_policy(env_cfg: EnvConfig, cfg: ExpertConfig = ExpertConfig()):
    n_obs = env_cfg.n_observed
    low, high = jnp.asarray(env_cfg.action_low), jnp.asarray(env_cfg.action_high)

    def policy(obs):
        ee_vel = obs[..., 3:6]
        rel_target = obs[..., 6:9]
        target_vel = obs[..., 9:12] + ee_vel
        rel_obs = obs[..., 12 : 12 + 3 * n_obs].reshape(obs.shape[:-1] + (n_obs, 3))
        attraction = cfg.gain * rel_target + target_vel * env_cfg.ctrl_dt
        dist = jnp.linalg.norm(rel_obs, axis=-1, keepdims=True)
        unit = rel_obs / jnp.maximum(dist, 1e-6)
        s = jnp.maximum(dist - cfg.clearance_radius, 1e-3)
        push = jnp.where(s < cfg.influence, cfg.repulsion * (1.0 / s - 1.0 / cfg.influence) / s**2, 0.0)
        repulsion = jnp.sum(-unit * push, axis=-2)
        return jnp.clip(attraction + repulsion, low, high)

    return policy
