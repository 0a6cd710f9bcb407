"""Several runs' learners in one program, stepping together through one batched environment.

At the paper's protocol the GPU is latency-bound: a training step costs about the number of
kernels it launches (``../shared/gpu/ANCHORS.md``). Run one after another, the Table 2 grid's
eight programs each launch the environment's kernels (IK, frames, distances, task) every step.
Here the runs' agents share one ``vmap``-ed environment step: each time step, every learner acts
on its own slice of the observations, the environment steps all agents at once, and every
learner learns from its slice. The learners differ in shape (replay mechanism, algorithm,
seed count), so they stay separate computations inside the program; only the environment, whose
state has the same shape for every agent, is shared.

    init, run = make_lockstep([cfg_a, cfg_b])          # configs that share their env config
    tss = init()                                       # one TrainState per run (seeds leading)
    tss, metrics = jax.jit(run, static_argnums=1)(tss, 5)   # metrics[i]: run i's (seeds, 5)

Each run's agents get the same keys, states and metrics as in a program of their own
(``train.make_episodes``), up to float rounding where XLA batches the environment differently
(``tests/test_lockstep.py``). Episodes only, as ``make_episodes``: NETM's GAIL rounds run as
calls of their own between blocks of episodes (``runner.run_blocks``).
"""

from __future__ import annotations

from typing import Optional, Sequence

import jax
import jax.numpy as jnp

from netm_jax import config_io
from netm_jax.agents.base import Transition
from netm_jax.train import make_env, make_learner, make_pipeline, reset_kwargs_of
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError


def check_shared_env(configs: Sequence[TrainConfig]) -> None:
    """The runs must step one environment: the same env config (the scenario may differ by
    ``scenario_sweep``, which each agent's reset takes) and environments per agent."""
    if not configs:
        raise ConfigError("make_lockstep: expected at least one config")
    first = config_io.to_dict(configs[0].env)
    for i, c in enumerate(configs[1:], start=1):
        theirs = config_io.to_dict(c.env)
        diff = sorted(k for k in first.keys() | theirs.keys() if first.get(k) != theirs.get(k))
        if diff:
            raise ConfigError(f"make_lockstep: config {i}'s env differs from config 0's in {', '.join('env.' + k for k in diff)}; "
                              "runs in one program share one environment")  # fmt: skip
        if c.num_envs != configs[0].num_envs:
            raise ConfigError(f"make_lockstep: config {i} has num_envs={c.num_envs}, config 0 {configs[0].num_envs}; they must be equal")
    if configs[0].env.backend != "mjx":
        raise ConfigError("make_lockstep runs the MJX backend (env.backend='mjx')")
    # A reward sweep's envs carry their constants in their state: the runs' states concatenate
    # only where every run carries the same ones (or none).
    carried = [sorted(set().union(*c.reward_sweep)) for c in configs]
    if any(k != carried[0] for k in carried):
        raise ConfigError(f"make_lockstep: the runs' reward_sweep constants differ ({carried}); runs in one program carry the same ones")


def check_trainable_together(configs: Sequence[TrainConfig]) -> None:
    """What ``runner.train_lockstep`` needs beyond one environment: runs that also end together."""
    check_shared_env(configs)
    lengths = {c.episodes for c in configs}
    if len(lengths) > 1:
        raise ConfigError(f"train_lockstep: the runs' episodes differ ({sorted(lengths)}); runs in one program end together")


def _concat(trees):
    return jax.tree.map(lambda *x: jnp.concatenate(x, axis=0), *trees)


def make_lockstep(configs: Sequence[TrainConfig], pipelines: Optional[Sequence] = None, env=None, learners: Optional[Sequence] = None):
    """(init() -> tuple of TrainStates, run(tss, n_episodes static) -> (tss, tuple of metrics
    (seeds_i, n))) for the runs ``configs``, their agents stepping one environment together.
    ``pipelines``: each run's NETM pipeline (``train.make_pipeline``; built when not given);
    ``learners``: each run's ``train.make_learner`` (reuse the runner's; built when not given)."""
    from netm_jax.runner import seed_keys  # the runner's keys, so each run's agents match a run of their own

    configs = list(configs)
    check_shared_env(configs)
    env = make_env(configs[0]) if env is None else env
    if learners is None:
        pipelines = [make_pipeline(c) for c in configs] if pipelines is None else list(pipelines)
        learners = [make_learner(c, env.observation_size, p) for c, p in zip(configs, pipelines)]
    resets = [reset_kwargs_of(c) for c in configs]
    sizes = [c.seeds for c in configs]
    offsets = [sum(sizes[:i]) for i in range(len(sizes))]

    def take(tree, i):  # run i's agents of a tree over all agents
        return jax.tree.map(lambda x: x[offsets[i]:offsets[i] + sizes[i]], tree)

    def init():
        return tuple(jax.vmap(lr.init)(seed_keys(c), jnp.arange(c.seeds)) for lr, c in zip(learners, configs))

    def reset(ts, reset_keys, reset_kwargs):  # one agent's envs
        return jax.vmap(lambda k: env.reset(k, **reset_kwargs(ts.seed_index)))(reset_keys)

    def episode(tss, _):
        keyed = [jax.vmap(lr.episode_keys)(ts) for lr, ts in zip(learners, tss)]
        tss = [k[0] for k in keyed]
        es = _concat([jax.vmap(lambda ts, rk, a=a: reset(ts, rk, a))(ts, k[1]) for ts, k, a in zip(tss, keyed, resets)])
        step_keys = tuple(jnp.swapaxes(k[2], 0, 1) for k in keyed)  # (T, seeds_i, key): scanned over T

        def step(carry, keys):
            tss, es = carry
            split = [jax.vmap(jax.random.split)(k) for k in keys]  # each agent's (k_act, k_learn), as in train
            with jax.named_scope("agent_act"):  # labels for benchmarks/kernel_census.py
                actions = [jax.vmap(lr.act)(ts, take(es.obs, i), s[:, 0]) for i, (lr, ts, s) in enumerate(zip(learners, tss, split))]
            with jax.named_scope("env_step"):
                nxt = jax.vmap(jax.vmap(env.step))(es, jnp.concatenate(actions, axis=0))
            out_ts, infos = [], []
            with jax.named_scope("learn"):
                for i, (lr, ts, s, a) in enumerate(zip(learners, tss, split, actions)):
                    o, r, n = take(es.obs, i), take(nxt.reward, i), take(nxt.obs, i)
                    ts, info = jax.vmap(lr.learn)(ts, Transition(o, a, r, n, jnp.zeros_like(r)), s[:, 1])
                    out_ts.append(ts)
                    infos.append(info)
            return (out_ts, nxt), infos

        (tss, es), infos = jax.lax.scan(step, (tss, es), step_keys)
        ends = [jax.vmap(lr.end_episode)(ts, take(es.metrics, i), jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), info))
                for i, (lr, ts, info) in enumerate(zip(learners, tss, infos))]  # fmt: skip
        return [e[0] for e in ends], [e[1] for e in ends]

    def run(tss, n_episodes: int):
        tss, ms = jax.lax.scan(episode, list(tss), None, length=n_episodes)
        return tuple(tss), tuple(jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), m) for m in ms)  # (seeds_i, n) as jit_chunk's

    return init, run


__all__ = ["make_lockstep", "check_shared_env", "check_trainable_together"]
