"""The cpu backend's jittable env (envs/callback_env.py) against the host-stepped one it mirrors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from netm_jax import envs
from netm_jax.envs.callback_env import PandaCallbackEnv
from netm_jax.envs.cpu_env import stack_states
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError


@pytest.mark.parametrize("dynamics", ["physics", "kinematic"])
def test_a_rollout_agrees_with_the_host_stepped_cpu_env(cpu_env_factory, dynamics):
    # Same MuJoCo C physics; the IK's kinematics from the hinge chain (float32) instead of MuJoCo C's,
    # and the joints carried in float32: agreement to float32 rounding, over an episode's worth of steps.
    host = cpu_env_factory("dynamic", "gsr", dynamics=dynamics)
    jit_env = PandaCallbackEnv(host.cfg)
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    a = stack_states([host.reset(k) for k in keys])
    b = jax.jit(jax.vmap(jit_env.reset))(keys)
    np.testing.assert_array_equal(a.obs, b.obs)
    step = jax.jit(jax.vmap(jit_env.step))
    actions = np.random.default_rng(0).uniform(-0.12, 0.12, (30, 2, 3)).astype(np.float32)  # some outside the box
    for act in actions:
        a, b = host.step_many(a, act), step(b, act)
        np.testing.assert_allclose(b.pipeline_state.qpos, a.pipeline_state.qpos, atol=2e-5)
        np.testing.assert_allclose(b.obs, a.obs, atol=1e-4)
        np.testing.assert_allclose(b.reward, a.reward, rtol=1e-4, atol=1e-3)
        for k in ("within", "collision", "accuracy"):
            np.testing.assert_array_equal(b.metrics[k], a.metrics[k])


def test_the_callback_takes_any_leading_axes(cpu_env_factory):
    # Seeds x environments: the callback flattens the leading axes and gives them back, in order.
    env = PandaCallbackEnv(cpu_env_factory("dynamic", "gsr").cfg)
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    acts = jnp.asarray(np.random.default_rng(1).uniform(-0.1, 0.1, (4, 3)), jnp.float32)
    flat = jax.jit(lambda k, a: jax.vmap(env.step)(jax.vmap(env.reset)(k), a))(keys, acts)

    def nest(f):
        return jax.vmap(jax.vmap(f))

    nested = jax.jit(lambda k, a: nest(env.step)(nest(env.reset)(k), a))(keys.reshape(2, 2, -1), acts.reshape(2, 2, 3))
    for x, y in zip(jax.tree.leaves(flat), jax.tree.leaves(nested)):
        np.testing.assert_array_equal(np.asarray(x).reshape(np.shape(y)), y)


def test_a_bad_cpu_loop_is_refused_by_name():
    with pytest.raises(ConfigError, match=r"cpu_loop='device' is not one of 'host', 'jit'"):
        TrainConfig(env=envs.make_config(backend="cpu"), cpu_loop="device")
