"""The scripted expert reaches the target and steers the hand away from a cube."""

import jax
import jax.numpy as jnp
import numpy as np

from netm_jax import envs, expert


def test_expert_reaches_static_target(cpu_env_factory):
    env = cpu_env_factory("static", "osr", dynamics="kinematic")
    policy = jax.jit(expert.make_policy(env.cfg))
    s = env.reset(jax.random.PRNGKey(3))
    for _ in range(30):
        s = env.step(s, np.asarray(policy(s.obs), np.float64))
    assert float(s.metrics["distance_target"]) < 0.02


def test_expert_pushes_away_from_a_close_cube():
    cfg = envs.make_config("static")
    policy = expert.make_policy(cfg)
    obs = np.zeros(30, np.float32)
    obs[6:9] = [0.3, 0.0, 0.0]  # target ahead along +x
    obs[12:15] = [0.15, 0.0, 0.0]  # a cube just ahead, on the way
    obs[15:21] = [1.0, 1.0, 1.0, -1.0, -1.0, -1.0]  # the others far away
    free = np.array(policy(jnp.asarray(np.concatenate([obs[:12], np.full(18, 5.0, np.float32)]))))
    blocked = np.array(policy(jnp.asarray(obs)))
    assert blocked[0] < free[0]
