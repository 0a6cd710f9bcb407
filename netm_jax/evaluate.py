"""Greedy (noise-free) episodes of trained actors, in their own scene or a changed one, with the
scripted expert beside them in the same episodes.

The actors come from a run folder or a policy file (netm_jax/trained.py); ``sets`` change the scene
(``env.FIELD=VALUE``, as ``--set`` reads them). Seed i of a run meets the episodes of every other
seed (the same keys), each in the scenario and reward it was trained on unless ``sets`` change them.
"""

from __future__ import annotations

from typing import Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from netm_jax import config_io, envs, expert, policy, trained
from netm_jax.envs.rollout import rollout
from netm_jax.train import reset_kwargs_of
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError

METRICS = ("accuracy", "safe_rate", "episode_reward", "success")


def scene_config(config: TrainConfig, sets: Sequence[str] = (), backend: Optional[str] = None) -> TrainConfig:
    """``config`` with its scene changed by ``sets`` (``env.FIELD=VALUE`` only: the actors are fixed).
    Setting ``env.scenario`` puts every seed in that scenario (a run over both loses its split)."""
    data = config_io.to_dict(config)
    for item in sets:
        if not item.startswith("env."):
            raise ConfigError(f"--set {item!r}: evaluation changes the scene only (env.FIELD=VALUE)")
        if item.split("=", 1)[0] == "env.scenario":
            data["scenario_sweep"] = []
    if backend is not None:
        sets = [*sets, f"env.backend={backend}"]
    return config_io.from_dict(config_io.apply_sets(data, sets))


def cpu_rollout(env, act, keys, length: int, keep_path: bool, reset_kwargs=None, on_step=None):
    """The CPU backend's counterpart of :func:`netm_jax.envs.rollout.rollout`: a host loop, one
    episode per key; returns (final metrics, trajectory) as NumPy arrays, leading axis = episode.
    ``on_step(episode, state)``, where given, sees every step's new state (``netm-jax render`` draws it)."""
    finals, trajs = [], []
    for e, k in enumerate(keys):
        st = env.reset(k, **(reset_kwargs or {}))
        traj = {"reward": [], "ee_pos": [], "target_pos": [], "obstacle_pos": []}
        for _ in range(length):
            st = env.step(st, np.asarray(act(st.obs), np.float64))
            if on_step is not None:
                on_step(e, st)
            traj["reward"].append(float(st.reward))
            if keep_path:
                t = st.pipeline_state.task
                traj["ee_pos"].append(np.asarray(t.ee_pos))
                traj["target_pos"].append(np.asarray(t.motion.target_pos))
                traj["obstacle_pos"].append(np.asarray(t.motion.obstacle_pos))
        finals.append({m: float(st.metrics[m]) for m in METRICS})
        trajs.append({k: np.asarray(v) for k, v in traj.items() if v})

    def stack(rows):
        return {k: np.stack([r[k] for r in rows]) for k in rows[0]}

    return stack(finals), stack(trajs)


def _roll_mjx(env, config, act_of_seed, seeds, key, episodes, keep_path):
    reset_kwargs = reset_kwargs_of(config)

    def one(i):
        return rollout(env, act_of_seed(i), key, episodes, keep_path, **reset_kwargs(i))

    final, traj = jax.jit(jax.vmap(one))(jnp.arange(seeds))
    return jax.tree.map(np.asarray, (final, traj))


def _roll_cpu(env, config, act_of_seed, seeds, key, episodes, keep_path):
    reset_kwargs = reset_kwargs_of(config)
    keys = jax.random.split(key, episodes)
    per_seed = [
        cpu_rollout(env, act_of_seed(i), keys, config.env.episode_length, keep_path, reset_kwargs(i))
        for i in range(seeds)
    ]
    return jax.tree.map(lambda *xs: np.stack(xs), *per_seed)


def rollouts(
    source: str,
    episodes: int,
    backend: Optional[str] = None,
    seed: int = 12345,
    keep_path: bool = False,
    sets: Sequence[str] = (),
    with_expert: bool = False,
):
    """Greedy episodes of every seed's actor: (config, final metrics, trajectories[, the expert's
    (final metrics, trajectories)]), each array with leading axes (seed, episode); ``keep_path`` adds
    end-effector, target and obstacle positions per step. ``with_expert`` rolls the scripted expert
    in the very same episodes (same keys and scenario per seed)."""
    p = trained.policy_of(source)
    config = scene_config(trained.config_of(p), sets, backend)
    if config.env.observation_size != p.observation_size:
        raise ConfigError(
            f"--set changes the observation to {config.env.observation_size} numbers; the actors read "
            f"{p.observation_size}"
        )
    env = envs.from_config(config.env)
    key = jax.random.PRNGKey(seed)
    scripted = expert.make_policy(config.env)
    if config.env.backend == "mjx":
        roll = _roll_mjx
        ks, bs = [jnp.asarray(k) for k in p.kernels], [jnp.asarray(b) for b in p.biases]
        centre, half = jnp.asarray(p.action_centre), jnp.asarray(p.action_half)

        def act_of_seed(i):
            layers = ([k[i] for k in ks], [b[i] for b in bs])
            return lambda obs: policy.forward(*layers, centre, half, obs, xp=jnp)

        expert_of_seed = lambda i: scripted  # noqa: E731
    else:
        roll = _roll_cpu
        act_of_seed = lambda i: lambda obs: p(np.asarray(obs), seed=i)  # noqa: E731 (NumPy, no JAX)
        jitted = jax.jit(scripted)
        expert_of_seed = lambda i: jitted  # noqa: E731
    final, traj = roll(env, config, act_of_seed, p.seeds, key, episodes, keep_path)
    final = {k: final[k] for k in METRICS}
    if not with_expert:
        return config, final, traj
    e_final, e_traj = roll(env, config, expert_of_seed, p.seeds, key, episodes, keep_path)
    return config, final, traj, ({k: e_final[k] for k in METRICS}, e_traj)


def _summary(final: dict) -> dict:
    per_seed = {k: np.asarray(v).mean(axis=1) for k, v in final.items()}
    per_seed["reward"] = per_seed.pop("episode_reward")
    return {k: {"mean": float(v.mean()), "std": float(v.std()), "per_seed": v.tolist()} for k, v in per_seed.items()}


def evaluate(
    source: str, episodes: int, backend: Optional[str] = None, seed: int = 12345, sets: Sequence[str] = ()
) -> dict:
    """Per-seed means (and over seeds) of the actors' greedy episodes, the expert's in the same
    episodes under "expert", and each seed's scenario under "scenarios"."""
    config, final, _, (e_final, _) = rollouts(source, episodes, backend, seed, sets=sets, with_expert=True)
    return {
        **_summary(final),
        "expert": _summary(e_final),
        "scenarios": [g["scenario"] for g in trained.seed_groups(config)],
        "sets": list(sets),
        "episodes": episodes,
    }
