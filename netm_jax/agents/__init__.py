"""DDPG and SAC with one functional surface: ``init``, ``act``, ``update``.

agent = agents.get("sac")
state = agent.init(key, obs_size, action_size, AgentConfig(algo="sac"), low, high)
action = agent.act(state, obs, key, explore=True)
state, info = agent.update(state, batch, weights)   # info: critic/actor loss, td_error, temperature
"""

from __future__ import annotations

from types import ModuleType

import importlib

from netm_jax.agents.config import ALGOS, AgentConfig
from netm_jax.validation import choice

__all__ = ["get", "AgentConfig", "ALGOS", "Transition", "ddpg", "sac"]


def get(algo: str) -> ModuleType:
    choice("algo", algo, ALGOS)
    return importlib.import_module(f"netm_jax.agents.{algo}")


def __getattr__(name):
    # The agents need JAX; AgentConfig does not, so a command line can read it without JAX.
    if name in ALGOS:
        return importlib.import_module(f"netm_jax.agents.{name}")
    if name == "Transition":
        from netm_jax.agents.base import Transition

        return Transition
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
