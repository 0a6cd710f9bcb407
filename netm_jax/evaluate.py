"""Evaluate a run folder's final agents with their greedy (noise-free) policies."""

from __future__ import annotations

import json
import pathlib
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from netm_jax import agents, config_io, envs
from netm_jax.envs.rollout import rollout
from netm_jax.train import make_learner
from netm_jax.validation import ConfigError


def load_run(run_dir: str, backend: Optional[str] = None):
    """(TrainConfig, agent states stacked over seeds) from a run folder."""
    d = pathlib.Path(run_dir)
    for name in ("config.json", "agent.msgpack"):
        if not (d / name).is_file():
            raise ConfigError(f"{run_dir!r} is not a finished run folder: {name} is missing")
    try:
        config = config_io.from_dict(json.loads((d / "config.json").read_text()))
    except json.JSONDecodeError as err:
        raise ConfigError(f"{run_dir}/config.json does not parse: {err}") from None
    if backend is not None:
        config = config.replace(env=config.env.replace(backend=backend))
    env = envs.from_config(config.env)
    learner = make_learner(config, env.observation_size)
    template = jax.eval_shape(jax.vmap(learner.init), jnp.zeros((config.seeds, 2), jnp.uint32)).agent
    template = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), template)
    try:
        agent_states = serialization.from_bytes(template, (d / "agent.msgpack").read_bytes())
    except Exception as err:  # noqa: BLE001
        raise ConfigError(f"{run_dir}/agent.msgpack does not match its config.json: {err}") from None
    return config, env, agent_states


def evaluate_run(run_dir: str, episodes: int, backend: Optional[str] = None, seed: int = 12345) -> dict:
    config, env, states = load_run(run_dir, backend)
    agent = agents.get(config.agent.algo)
    key = jax.random.PRNGKey(seed)
    if config.env.backend == "mjx":

        def one_seed(agent_state):
            policy = lambda obs: agent.act(agent_state, obs, jax.random.PRNGKey(0), False)  # noqa: E731
            return rollout(env, policy, key, episodes)[0]

        final = jax.jit(jax.vmap(one_seed))(states)
        per_seed = {k: np.asarray(final[k]).mean(axis=1) for k in ("accuracy", "safe_rate", "episode_reward", "success")}
    else:
        act = jax.jit(lambda s, o: agent.act(s, o, jax.random.PRNGKey(0), False))
        rows = []
        for i in range(config.seeds):
            s_i = jax.tree.map(lambda x: x[i], states)
            ep = []
            for k in jax.random.split(key, episodes):
                st = env.reset(k)
                for _ in range(config.env.episode_length):
                    st = env.step(st, np.asarray(act(s_i, st.obs), np.float64))
                ep.append({m: float(st.metrics[m]) for m in ("accuracy", "safe_rate", "episode_reward", "success")})
            rows.append({m: np.mean([e[m] for e in ep]) for m in ep[0]})
        per_seed = {m: np.array([r[m] for r in rows]) for m in rows[0]}
    per_seed["reward"] = per_seed.pop("episode_reward")
    return {k: {"mean": float(v.mean()), "std": float(v.std()), "per_seed": v.tolist()} for k, v in per_seed.items()}
