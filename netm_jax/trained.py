"""The trained actors of a run: read from its folder, or from a policy file (netm_jax/policy.py).

``policy_of(source)`` takes either and gives the same :class:`netm_jax.policy.Policy`;
``export(run_dir, out)`` writes a run folder's as a file (``netm-jax export``).
"""

from __future__ import annotations

import pathlib
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from netm_jax import checkpoint, config_io, envs, policy
from netm_jax.learner import make_learner
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError


def load_run(run_dir: str, backend: Optional[str] = None):
    """(TrainConfig, env, agent states stacked over seeds) from a finished run folder."""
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


def _dense_layers(actor_params) -> tuple[list, list]:
    """(kernels, biases) of the actor's MLP, input layer first, each stacked over seeds."""
    mlp = actor_params["params"]["MLP_0"]
    names = sorted(mlp, key=lambda name: int(name.split("_")[1]))  # Dense_2 before Dense_10
    return [np.asarray(mlp[n]["kernel"]) for n in names], [np.asarray(mlp[n]["bias"]) for n in names]


def seed_groups(config: TrainConfig) -> list:
    """Per seed: the scenario and reward it was trained on (its sweep group's, else the run's own)."""
    labels, n = config.group_labels(), config.per_group()
    out = []
    for i in range(config.seeds):
        g = labels[i // n]
        row = {"scenario": g["scenario"], "reward": config.env.reward.name}
        row.update({k: g[k] for k in ("alpha_per",) if k in g})
        if "reward" in g:
            row["reward_changes"] = g["reward"]
        out.append(row)
    return out


def policy_of_states(config: TrainConfig, states, source: str = "") -> policy.Policy:
    """The greedy policies of agent states stacked over ``config.seeds`` (a run's, or fresh ones from init)."""
    kernels, biases = _dense_layers(jax.device_get(states.actor_params))
    scale = jax.device_get(states.scale)
    meta = {
        "algo": config.agent.algo,
        "source": source,
        "observation_layout": [list(row) for row in config.env.observation_layout],
        "seed_groups": seed_groups(config),
        "config": config_io.to_dict(config),
    }
    # The action box is the env's, the same for every seed: one copy.
    return policy.Policy(kernels, biases, np.asarray(scale.centre)[0], np.asarray(scale.half)[0], meta)


def policy_of_run(run_dir: str, per_group: Optional[int] = None) -> policy.Policy:
    """``per_group``: keep the first that many seeds of each group (scenario, PER alpha, reward constants) of
    a sweep, or of the run; None keeps every seed."""
    config, _, states = load_run(run_dir)
    if per_group is not None:
        n = config.per_group()
        if not 1 <= per_group <= n:
            raise ConfigError(f"--seeds-per-group must be in [1, {n}] ({run_dir} has {n} seeds a group)")
        keep = np.concatenate([np.arange(g * n, g * n + per_group) for g in range(config.groups())])
        states = jax.tree.map(lambda x: x[keep], jax.device_get(states))
        config = config.replace(seeds=per_group * config.groups())
    return policy_of_states(config, states, str(pathlib.Path(run_dir)))


def policy_of(source: str) -> policy.Policy:
    """A run folder's or a policy file's greedy actors."""
    if pathlib.Path(source).is_dir():
        return policy_of_run(source)
    if not pathlib.Path(source).is_file():
        raise ConfigError(f"{source!r} is neither a run folder nor a policy file")
    try:
        return policy.load(source)
    except ValueError as err:
        raise ConfigError(str(err)) from None


def config_of(p: policy.Policy) -> TrainConfig:
    return config_io.from_dict(p.config)


def export(run_dir: str, out: str, per_group: Optional[int] = None) -> pathlib.Path:
    return policy_of_run(run_dir, per_group).save(out)
