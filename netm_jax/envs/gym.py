"""Gymnasium wrapper of the CPU backend, so Stable-Baselines3 and friends train on the same task.

    import gymnasium, netm_jax.envs.gym  # registers the ids
    env = gymnasium.make("NetmPanda-dynamic-v0", reward="gsr")

Episodes are never cut short by the task (the paper counts collisions, it does not end on them):
``terminated`` is always False and ``truncated`` is True after ``episode_length`` steps.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import jax
import numpy as np
from gymnasium import spaces

from netm_jax.envs import make_config
from netm_jax.envs.cpu_env import PandaCpuEnv


class NetmPandaEnv(gymnasium.Env):
    metadata = {"render_modes": []}

    def __init__(self, scenario: str = "static", reward: str = "osr", **overrides: Any):
        cfg = make_config(scenario, reward, "cpu", **overrides)
        self.env = PandaCpuEnv(cfg)
        self.observation_space = spaces.Box(-np.inf, np.inf, (cfg.observation_size,), np.float32)
        self.action_space = spaces.Box(
            np.asarray(cfg.action_low, np.float32), np.asarray(cfg.action_high, np.float32), dtype=np.float32
        )
        self._state = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        key = jax.random.PRNGKey(int(self.np_random.integers(0, 2**31 - 1)))
        self._state = self.env.reset(key)
        return np.asarray(self._state.obs, np.float32), self._info()

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        self._state = self.env.step(self._state, np.asarray(action, np.float64))
        truncated = bool(self._state.done)
        return np.asarray(self._state.obs, np.float32), float(self._state.reward), False, truncated, self._info()

    def _info(self) -> dict:
        s = self._state
        info = {k: float(v) for k, v in s.metrics.items()}
        info.update({f"reward_{k}": float(v) for k, v in s.info["reward_terms"].items()})
        info["min_distance"] = float(s.info["min_distance"])
        return info


for _scenario in ("static", "dynamic"):
    _id = f"NetmPanda-{_scenario}-v0"
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point="netm_jax.envs.gym:NetmPandaEnv", kwargs={"scenario": _scenario})
