"""Gymnasium wrapper of the CPU backend, so Stable-Baselines3 and friends train on the same task.

    import gymnasium, netm_jax.envs.gym  # registers the ids
    env = gymnasium.make("NetmPanda-dynamic-v0", reward="gsr")

Episodes are never cut short by the task (the paper counts collisions, it does not end on them):
``terminated`` is always False and ``truncated`` is True after ``episode_length`` steps.

``render_mode="rgb_array"``: ``render()`` returns the scene as an RGB array (netm_jax/render.py's
camera, the end-effector's trail this episode). Importing this module picks MuJoCo's OpenGL backend
where ``MUJOCO_GL`` is unset and no display is open (EGL with an NVIDIA GPU, else OSMesa).
"""

from __future__ import annotations

import netm_jax.gl_backend  # noqa: F401, I001 (MUJOCO_GL chosen before MuJoCo is imported)
from typing import Any

import gymnasium
import jax
import numpy as np
from gymnasium import spaces

from netm_jax.envs import make_config
from netm_jax.envs.cpu_env import PandaCpuEnv


class NetmPandaEnv(gymnasium.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, scenario: str = "static", reward: str = "osr", render_mode: str | None = None, **overrides: Any):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode, self._painter, self._trail = render_mode, None, []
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
        self._state, self._trail = self.env.reset(key), []
        return np.asarray(self._state.obs, np.float32), self._info()

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        self._state = self.env.step(self._state, np.asarray(action, np.float64))
        self._trail.append(np.asarray(self._state.pipeline_state.task.ee_pos, np.float64))
        truncated = bool(self._state.done)
        return np.asarray(self._state.obs, np.float32), float(self._state.reward), False, truncated, self._info()

    def render(self):
        if self.render_mode is None:
            return None
        if self._state is None:
            raise RuntimeError("call reset() before render()")
        if self._painter is None:
            from netm_jax.render import Painter

            self._painter = Painter(self.env)
        return self._painter.draw(self._state, self._trail)

    def close(self):
        if self._painter is not None:
            self._painter.close()
            self._painter = None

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
