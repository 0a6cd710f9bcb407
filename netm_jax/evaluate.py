"""Evaluate a run folder's final agents with their greedy (noise-free) policies."""

from __future__ import annotations

import functools
import pathlib
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from netm_jax import agents, checkpoint, config_io, envs
from netm_jax.envs.rollout import rollout
from netm_jax.learner import make_learner
from netm_jax.train import reset_kwargs_of
from netm_jax.validation import ConfigError


def load_run(run_dir: str, backend: Optional[str] = None):
    """(TrainConfig, agent states stacked over seeds) from a run folder."""
    d = pathlib.Path(run_dir)
    for name in ("config.json", "agent.msgpack"):
        if not (d / name).is_file():
            hint = ""
            if name == "agent.msgpack" and checkpoint.steps(d):
                hint = f" (a run stopped early: `netm-jax train --resume --out {run_dir}` finishes it)"
            elif name == "agent.msgpack":
                hint = (
                    " and it holds no checkpoint (a committed or merged run keeps its metrics only): "
                    f"`netm-jax train --config {run_dir}/config.json --out NEW_FOLDER` trains its config again"
                )
            raise ConfigError(f"{run_dir!r} is not a finished run folder: {name} is missing{hint}")
    config = config_io.read_run_config(d)
    if backend is not None:
        config = config.replace(env=config.env.replace(backend=backend))
    env = envs.from_config(config.env)
    learner = make_learner(config, env.observation_size)
    template = jax.eval_shape(jax.vmap(learner.init), jnp.zeros((config.seeds, 2), jnp.uint32)).agent
    template = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), template)
    try:
        agent_states = serialization.from_bytes(template, (d / "agent.msgpack").read_bytes())
    except Exception as err:
        raise ConfigError(f"{run_dir}/agent.msgpack does not match its config.json: {err}") from None
    return config, env, agent_states


def _greedy(agent, agent_state):
    return lambda obs: agent.act(agent_state, obs, jax.random.PRNGKey(0), False)


def _cpu_rollout(env, act, keys, length: int, keep_path: bool, reset_kwargs=None):
    """The CPU backend's counterpart of :func:`netm_jax.envs.rollout.rollout`: a host loop, one
    episode per key; returns (final metrics, trajectory) as NumPy arrays, leading axis = episode."""
    finals, trajs = [], []
    for k in keys:
        st = env.reset(k, **(reset_kwargs or {}))
        traj = {"reward": [], "ee_pos": [], "target_pos": [], "obstacle_pos": []}
        for _ in range(length):
            st = env.step(st, np.asarray(act(st.obs), np.float64))
            traj["reward"].append(float(st.reward))
            if keep_path:
                t = st.pipeline_state.task
                traj["ee_pos"].append(np.asarray(t.ee_pos))
                traj["target_pos"].append(np.asarray(t.motion.target_pos))
                traj["obstacle_pos"].append(np.asarray(t.motion.obstacle_pos))
        finals.append({m: float(st.metrics[m]) for m in ("accuracy", "safe_rate", "episode_reward", "success")})
        trajs.append({k: np.asarray(v) for k, v in traj.items() if v})

    def stack(rows):
        return {k: np.stack([r[k] for r in rows]) for k in rows[0]}

    return stack(finals), stack(trajs)


def rollouts(run_dir: str, episodes: int, backend: Optional[str] = None, seed: int = 12345, keep_path: bool = False):
    """Greedy episodes of every seed's final agent: (config, final metrics, trajectories), each
    array with leading axes (seed, episode); ``keep_path`` adds end-effector, target and obstacle
    positions per step. Every seed's agent meets the same episodes (the same keys)."""
    config, env, states = load_run(run_dir, backend)
    agent = agents.get(config.agent.algo)
    key = jax.random.PRNGKey(seed)
    reset_kwargs = reset_kwargs_of(config)  # a sweep's agents meet their own scenario and reward
    if config.env.backend == "mjx":

        def one(s, i):
            return rollout(env, _greedy(agent, s), key, episodes, keep_path, **reset_kwargs(i))

        final, traj = jax.jit(jax.vmap(one))(states, jnp.arange(config.seeds))
        final, traj = jax.tree.map(np.asarray, (final, traj))
    else:
        act_of = jax.jit(lambda s, obs: _greedy(agent, s)(obs))  # compiled once for every seed
        per_seed = []
        for i in range(config.seeds):
            act = functools.partial(act_of, jax.tree.map(lambda x: x[i], states))
            per_seed.append(
                _cpu_rollout(
                    env, act, jax.random.split(key, episodes), config.env.episode_length, keep_path, reset_kwargs(i)
                )
            )
        final, traj = jax.tree.map(lambda *xs: np.stack(xs), *per_seed)
    final = {k: final[k] for k in ("accuracy", "safe_rate", "episode_reward", "success")}
    return config, final, traj


def evaluate_run(run_dir: str, episodes: int, backend: Optional[str] = None, seed: int = 12345) -> dict:
    _, final, _ = rollouts(run_dir, episodes, backend, seed)
    per_seed = {k: np.asarray(v).mean(axis=1) for k, v in final.items()}
    per_seed["reward"] = per_seed.pop("episode_reward")
    return {k: {"mean": float(v.mean()), "std": float(v.std()), "per_seed": v.tolist()} for k, v in per_seed.items()}
