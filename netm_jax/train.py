"""The training program: pure, jitted, vmapped across seeds (PureJaxRL / Brax style).

    train = make_train(config)                     # the mjx backend, or the cpu backend with cpu_loop="jit"
    final, metrics = jax.jit(jax.vmap(train))(jax.random.split(key, seeds))

One episode is a ``lax.scan`` over its 100 steps; each step the agent acts (uniform random
actions during the warm-up), the ``num_envs`` environments step, the replay mechanism takes the
transitions, and ``updates_per_step`` gradient updates run (a nested ``lax.scan``) once the
warm-up is over (:mod:`netm_jax.learner`). Episodes are scanned in chunks (:func:`make_chunk`,
:func:`make_episodes`), so a thin host loop (:mod:`netm_jax.host_loop`) can print progress, write
metrics and stop early between chunks. :func:`initial_state` is every seed's fresh state, the one a
checkpoint restores into.
"""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp

from netm_jax import envs
from netm_jax.agents.base import Transition
from netm_jax.envs.callback_env import PandaCallbackEnv
from netm_jax.gail import pipeline as gail_pipeline
from netm_jax.gail.rounds import gail_every, gail_round
from netm_jax.learner import Learner, TrainState, make_learner
from netm_jax.sharding import vmap_seeds
from netm_jax.train_config import TrainConfig


def seed_keys(config: TrainConfig):
    """Agent i's key: seed + i, or in a sweep of G groups seed + i % (seeds / G), so that each group
    meets the same seeds as a run of its own."""
    return jnp.stack([jax.random.PRNGKey(config.seed + i % config.per_group()) for i in range(config.seeds)])


def jit_init(config: TrainConfig, pipeline, mesh=None):
    """(jitted init over the seeds, its one argument: a tuple of seed keys, seed indices and NETM's
    demonstrations). The demonstrations are an argument, not constants: the program (the
    generator's behaviour cloning) is the same whatever the expert's successes, so it can be
    compiled before they are known (``netm_jax.precompile``)."""
    init = make_learner(config, config.env.observation_size, pipeline).init
    args = (seed_keys(config), jnp.arange(config.seeds))
    if pipeline is None:
        return jax.jit(lambda a: vmap_seeds(init, mesh)(*a)), args
    return jax.jit(lambda a: vmap_seeds(init, mesh, in_axes=(0, 0, None))(*a)), args + (pipeline.demos,)


def initial_state(config: TrainConfig, pipeline="auto", mesh=None, wrap=None):
    """The seeds' fresh training state (also the template a checkpoint restores into), split over
    ``mesh``'s devices when one is given (:mod:`netm_jax.sharding`). ``wrap``: a function that takes
    the jitted init and returns what to call instead (a program compiled elsewhere, ``netm_jax.precompile``)."""
    pipeline = gail_pipeline.for_run(config) if pipeline == "auto" else pipeline
    jitted, args = jit_init(config, pipeline, mesh)
    return (jitted if wrap is None else wrap(jitted))(args)


def dynamic_of(config: TrainConfig):
    """Agent index -> its scenario's ``dynamic`` flag under ``scenario_sweep`` (a traced bool from
    a traced index, a bool from an int); None without the sweep (the env's own scenario)."""
    if not config.scenario_sweep:
        return lambda agent_index: None
    flags = [g["scenario"] == "dynamic" for g in config.group_labels()]
    table, n = jnp.asarray(flags), config.per_group()
    return lambda i: flags[i // n] if isinstance(i, int) else table[i // n]


def reward_values_of(config: TrainConfig):
    """Agent index -> its group's reward constants under ``reward_sweep`` (a dict of traced
    scalars from a traced index, of floats from an int; every group the same keys, the config's
    value where a group leaves one unset); None without the sweep (the config's, compiled in)."""
    if not config.reward_sweep:
        return lambda agent_index: None
    keys = sorted(set().union(*config.reward_sweep))
    base = config.env.reward
    rows = [{k: g["reward"].get(k, getattr(base, k)) for k in keys} for g in config.group_labels()]
    table, n = {k: jnp.asarray([r[k] for r in rows], jnp.float32) for k in keys}, config.per_group()
    return lambda i: rows[i // n] if isinstance(i, int) else {k: v[i // n] for k, v in table.items()}


def reset_kwargs_of(config: TrainConfig):
    """Agent index -> the keyword arguments of its env's ``reset`` (``env.reset(key, **kw)``): its
    group's scenario flag (``dynamic``) and reward constants (``reward_values``), each only where a
    sweep sets it, so that an env of another kind without sweeps need take neither."""
    dynamic, reward_values = dynamic_of(config), reward_values_of(config)

    def kwargs(i):
        kw = {"dynamic": dynamic(i), "reward_values": reward_values(i)}
        return {k: v for k, v in kw.items() if v is not None}

    return kwargs


def jitted_loop(config: TrainConfig) -> bool:
    """Whether the run trains through the chunks of :func:`make_chunk` (the mjx backend, and the cpu
    backend with ``cpu_loop="jit"``) rather than the cpu backend's host loop (``cpu_loop.run_host``)."""
    return config.env.backend == "mjx" or config.cpu_loop == "jit"


def make_env(config: TrainConfig):
    """The run's environment: for the cpu backend's jitted loop the jittable one (envs/callback_env.py)."""
    if config.env.backend == "cpu" and config.cpu_loop == "jit":
        return PandaCallbackEnv(config.env)
    return envs.from_config(config.env)


def _episode_fn(config: TrainConfig, env, learner: Learner, keep: str = "select"):
    """One learner episode (the scan body of the chunks): reset, 100 steps of act / step / learn, end.
    ``keep``: ``learn``'s (:data:`netm_jax.learner.KEEP`), for every step of the episode."""
    reset_kwargs = reset_kwargs_of(config)

    def episode(ts: TrainState, _):
        ts, reset_keys, step_keys = learner.episode_keys(ts)
        env_state = jax.vmap(lambda k: env.reset(k, **reset_kwargs(ts.seed_index)))(reset_keys)

        def step(carry, key):
            ts, es = carry
            k_act, k_learn = jax.random.split(key)
            with jax.named_scope("agent_act"):  # labels for benchmarks/step_profile.py
                action = learner.act(ts, es.obs, k_act)
            with jax.named_scope("env_step"):
                nxt = jax.vmap(env.step)(es, action)
            tr = Transition(es.obs, action, nxt.reward, nxt.obs, jnp.zeros_like(nxt.reward))
            with jax.named_scope("learn"):
                ts, info = learner.learn(ts, tr, k_learn, keep)
            return (ts, nxt), info

        (ts, env_state), infos = jax.lax.scan(step, (ts, env_state), step_keys)
        return learner.end_episode(ts, env_state.metrics, infos)

    return episode


def _parts(config: TrainConfig, env, pipeline, learner, keep: str = "select"):
    if not jitted_loop(config):
        raise ValueError(
            "make_chunk runs the mjx backend, or the cpu backend with cpu_loop='jit'; "
            "the cpu backend's host loop is netm_jax.cpu_loop's"
        )
    env = make_env(config) if env is None else env
    pipeline = gail_pipeline.for_run(config) if pipeline == "auto" else pipeline
    learner = make_learner(config, env.observation_size, pipeline) if learner is None else learner
    return pipeline, learner, _episode_fn(config, env, learner, keep)


def make_episodes(
    config: TrainConfig, env=None, pipeline="auto", learner: Optional[Learner] = None, keep: str = "select"
):
    """(init(key) -> TrainState, run(TrainState, n_episodes static) -> (TrainState, metrics (n,))):
    learner episodes alone, no GAIL round (the host loop interleaves NETM's rounds as calls of their
    own: one program each compiles faster than the two in one, and the round's program is the
    pre-fill's). ``learner``: reuse one (the host loop's, whose GAIL round is already compiled).
    ``keep``: ``learn``'s for every step (:data:`netm_jax.learner.KEEP`; "always"/"never" where the
    caller knows every step of the call is past the warm-up, or in it: ``cpu_loop.KeepSchedule.chunk``)."""
    _, learner, episode = _parts(config, env, pipeline, learner, keep)

    def run(ts: TrainState, n_episodes: int):
        return jax.lax.scan(episode, ts, None, length=n_episodes)

    return learner.init, run


def make_chunk(config: TrainConfig, env=None, pipeline="auto", learner: Optional[Learner] = None):
    """(init(key) -> TrainState, run(TrainState, n_episodes static) -> (TrainState, metrics (n,))).

    With NETM's pipeline a GAIL round follows every ``gail.every``-th episode of the chunk, so
    chunks whose length is a multiple of it keep the schedule exact across chunks (the host loop's
    are). The whole schedule in one program, as :func:`make_train` needs; the host loop runs the same
    schedule as separate calls (:func:`make_episodes`, :func:`netm_jax.gail.rounds.gail_rounds`)."""
    pipeline, learner, episode = _parts(config, env, pipeline, learner)
    every = gail_every(config, pipeline)

    def run(ts: TrainState, n_episodes: int):
        if not every:
            return jax.lax.scan(episode, ts, None, length=n_episodes)
        # Blocks of `every` episodes, each followed by a GAIL round (no lax.cond: under vmap it
        # would become a select over the whole state), then the remainder without one.
        blocks, rest = divmod(n_episodes, every)

        def block(ts, _):
            ts, m = jax.lax.scan(episode, ts, None, length=every)
            return gail_round(learner, ts), m

        ts, m = jax.lax.scan(block, ts, None, length=blocks)
        m = jax.tree.map(lambda x: x.reshape((blocks * every,) + x.shape[2:]), m)
        if rest:
            ts, m_rest = jax.lax.scan(episode, ts, None, length=rest)
            m = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), m, m_rest)
        return ts, m

    return learner.init, run


def make_train(config: TrainConfig):
    """A pure ``train(key) -> (final TrainState, per-episode metrics)`` over ``config.episodes``."""
    init, run = make_chunk(config)

    def train(key):
        return run(init(key), config.episodes)

    return train
