"""DDPG and SAC with one functional surface: ``init``, ``act``, ``update``.

agent = agents.get("sac")
state = agent.init(key, obs_size, action_size, AgentConfig(algo="sac"), low, high)
action = agent.act(state, obs, key, explore=True)
state, info = agent.update(state, batch, weights)   # info: critic/actor loss, td_error, temperature
"""

from __future__ import annotations

from types import ModuleType

from netm_jax.agents import ddpg, sac
from netm_jax.agents.base import Transition
from netm_jax.agents.config import ALGOS, AgentConfig
from netm_jax.validation import choice

__all__ = ["get", "AgentConfig", "ALGOS", "Transition", "ddpg", "sac"]


def get(algo: str) -> ModuleType:
    choice("algo", algo, ALGOS)
    return {"ddpg": ddpg, "sac": sac}[algo]
