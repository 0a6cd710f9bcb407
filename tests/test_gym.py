"""The Gymnasium wrapper passes gymnasium's own environment checker."""

import importlib

import gymnasium
import numpy as np
from gymnasium.utils.env_checker import check_env

importlib.import_module("netm_jax.envs.gym")  # registers the ids


def test_check_env_passes():
    env = gymnasium.make("NetmPanda-dynamic-v0", reward="gsr", dynamics="kinematic").unwrapped
    check_env(env, skip_render_check=True)


def test_episode_truncates_at_its_length():
    env = gymnasium.make("NetmPanda-static-v0", dynamics="kinematic", episode_length=5, success_window=5)
    obs, info = env.reset(seed=3)
    assert obs.shape == (30,) and obs.dtype == np.float32
    for i in range(5):
        obs, r, terminated, truncated, info = env.step(env.action_space.sample())
        assert not terminated and truncated == (i == 4)
    assert {"accuracy", "safe_rate", "reward_attraction", "min_distance"} <= set(info)
