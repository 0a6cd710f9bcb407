"""The Panda dynamic-obstacle environment and its two backends.

from netm_jax import envs
env = envs.make(scenario="dynamic", reward="gsr", backend="mjx", dynamics="kinematic")
state = jax.jit(env.reset)(jax.random.PRNGKey(0))
state = jax.jit(env.step)(state, jnp.zeros(3))
"""

from __future__ import annotations

import dataclasses

from netm_jax.envs.config import BACKENDS, DYNAMICS, OBSTACLE_OBS, SCENARIOS, EnvConfig
from netm_jax.reward_config import RewardConfig
from netm_jax.validation import ConfigError

__all__ = ["make", "make_config", "EnvConfig", "RewardConfig", "SCENARIOS", "BACKENDS", "DYNAMICS", "OBSTACLE_OBS"]

_ENV_FIELDS = {f.name for f in dataclasses.fields(EnvConfig)} - {"reward"}
_REWARD_FIELDS = {f.name for f in dataclasses.fields(RewardConfig)} - {"name"}


def make_config(scenario: str = "static", reward: str = "osr", backend: str = "mjx", **overrides) -> EnvConfig:
    """Build a validated :class:`EnvConfig`. Reward constants (``c1``, ``eps``, ...) may be given
    flat among the overrides; unknown names are refused with the closest valid one."""
    env_kw, reward_kw = {}, {}
    for key, value in overrides.items():
        if key in _ENV_FIELDS:
            env_kw[key] = value
        elif key in _REWARD_FIELDS:
            reward_kw[key] = value
        else:
            import difflib

            close = difflib.get_close_matches(key, sorted(_ENV_FIELDS | _REWARD_FIELDS), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(f"unknown environment option {key!r}{hint}")
    return EnvConfig(scenario=scenario, backend=backend, reward=RewardConfig(name=reward, **reward_kw), **env_kw)


def make(scenario: str = "static", reward: str = "osr", backend: str = "mjx", **overrides):
    """The environment for ``scenario`` ("static" = paper scenario 1, "dynamic" = scenario 2)."""
    return from_config(make_config(scenario, reward, backend, **overrides))


def from_config(cfg: EnvConfig):
    if cfg.backend == "mjx":
        from netm_jax.envs.mjx_env import PandaMjxEnv

        return PandaMjxEnv(cfg)
    from netm_jax.envs.cpu_env import PandaCpuEnv

    return PandaCpuEnv(cfg)
