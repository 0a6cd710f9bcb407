"""The two loops that step a run's episodes from one chunk boundary to the next, and their schedule.

    run = train_loops.training_loop(config)   # run_jitted or run_host
    ts = run(config, on_chunk, ts, done)      # on_chunk(done, n, ts, metrics) -> stop?

- :func:`run_jitted`: each chunk's episodes as jitted programs (``sharding.jit_chunk``), GAIL rounds
  between blocks of them (:func:`run_blocks`): the mjx backend, and the cpu backend with
  ``cpu_loop="jit"`` (its callback env; one program per :class:`KeepSchedule` mode).
- :func:`run_host`: the cpu backend's host loop, MuJoCo C stepped from Python, one jitted learner
  call a step (:func:`learner_call`, its program picked by :class:`KeepSchedule`).

Both call ``on_chunk`` at each chunk's end; the run folder, checkpoints and progress around them
are :mod:`netm_jax.runner`'s.
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from netm_jax import envs, sharding, xla_flags
from netm_jax.agents.base import Transition
from netm_jax.envs.cpu_env import stack_states
from netm_jax.sharding import vmap_seeds
from netm_jax.train import KEEP, gail_every, jitted_loop, make_env, make_episodes, make_learner, reset_kwargs_of
from netm_jax.train_config import TrainConfig


def chunk_length(config: TrainConfig, every: int) -> int:
    """Episodes per chunk: ``chunk_episodes``, rounded up to a multiple of the GAIL schedule."""
    return config.chunk_episodes if not every else -(-config.chunk_episodes // every) * every


def next_chunk(config: TrainConfig, every: int, done: int) -> int:
    """The episodes of the chunk that starts at episode ``done``: a whole chunk, or what is left."""
    return min(chunk_length(config, every), config.episodes - done)


def block_length(n: int, every: int) -> int:
    """The episodes of :func:`run_blocks`' first call in a chunk of ``n``: ``every``, or all ``n`` without GAIL."""
    return min(every, n) if every else n


def run_blocks(episodes, rounds, ts, n: int, every: int):
    """``n`` episodes on the schedule of :func:`netm_jax.train.make_chunk`, as separate calls:
    ``episodes(ts, k)`` for blocks of ``every`` (all ``n`` at once without GAIL), each full block
    followed by ``rounds(ts, 1)``, one GAIL round. Returns (ts, metrics (seeds, n))."""
    ms = []
    while n > 0:
        k = block_length(n, every)
        ts, m = episodes(ts, k)
        ms.append(m)
        n -= k
        if every and k == every:
            ts, _ = rounds(ts, 1)
    return ts, (ms[0] if len(ms) == 1 else jax.tree.map(lambda *x: jnp.concatenate(x, axis=1), *ms))


def run_jitted(config: TrainConfig, on_chunk: Callable, ts, done: int, pipeline=None, mesh=None, learner=None, rounds=None):
    """Episodes ``done`` to ``config.episodes`` as jitted chunks (:func:`run_blocks`: blocks of episodes,
    NETM's GAIL round after each full block, ``rounds``), ``on_chunk(done, n, ts, metrics)`` after each
    chunk; stops early where it returns true. Returns the final state."""
    every = gail_every(config, pipeline)
    schedule = None
    if config.env.backend == "mjx":
        episodes = sharding.jit_chunk(make_episodes(config, pipeline=pipeline, learner=learner)[1], mesh)
    else:
        # The cpu backend's jitted loop (cpu_loop="jit"): each call's program keeps its updates as the
        # host loop's steps do (KeepSchedule), here a whole call at a time. On a CPU a program compiles in
        # seconds, and the select over the agent state costs 5-17 % of a step (the mjx backend on a GPU
        # keeps one program: its compile is a minute, a large part of a protocol run).
        # Compiled as the host loop's learner calls are (xla_flags.learner_compiler_options: XLA's fusion
        # emitters on; the callback env has no MJX kinematics, whose trap needs them off): 1.13-1.17x at 8
        # agents on a 2-core EPYC, within the noise at 1 (benchmarks/NOTES.md, session 45).
        learner = make_learner(config, config.env.observation_size, pipeline) if learner is None else learner
        env, options = make_env(config), xla_flags.learner_compiler_options(jax.default_backend())
        programs = {keep: sharding.jit_chunk(make_episodes(config, env, pipeline, learner, keep)[1], mesh, options) for keep in KEEP}
        schedule = keep_schedule(config, ts, done, learner, mesh)
        episodes = lambda ts, k: programs[schedule.chunk(k * config.env.episode_length)](ts, k)  # noqa: E731  (compiled at first use)
    while done < config.episodes:
        n = next_chunk(config, every, done)
        ts, metrics = run_blocks(episodes, rounds, ts, n, every)
        if schedule is not None:
            schedule.saw(metrics["replay_size"])
        done += n
        if on_chunk(done, n, ts, metrics):
            break
    return ts


def learner_call(learner, mesh=None, keep: str = "select"):
    """The CPU loop's per-step learner call ``(ts, transitions, key) -> (ts, info)``: ``learn``
    (the add, then the updates, kept as ``keep`` says: :data:`netm_jax.train.KEEP`) as one program,
    vmapped over seeds, jitted, the state donated (``benchmarks/cpu_update.py`` times it), compiled
    with :func:`netm_jax.xla_flags.learner_compiler_options`."""
    # seed_mesh's devices are the default backend's, so that backend is the learner's platform.
    return jax.jit(vmap_seeds(functools.partial(learner.learn, keep=keep), mesh), donate_argnums=0,
                   compiler_options=xla_flags.learner_compiler_options(jax.default_backend()))


class KeepSchedule:
    """Which learner call a CPU-loop step makes (:data:`netm_jax.train.KEEP`), decided on the host so
    that past the warm-up the program holds no select over the agent state (``learner_call``).

    A step keeps its updates where its agents' env steps, counted after it, reach the warm-up and
    the replay has something to draw from. The host counts the env steps (every agent steps
    together, so their counts are equal; where they are not, every step is "select"), and it knows
    the replay is non-empty once an episode's metrics said so for every agent: no mechanism's
    ``replay_size`` falls (it counts ring buffers and pools, whose adds take ``min(size + n,
    capacity)``, and NETM's expert pool, which a GAIL round only adds to). Until
    then a step past the warm-up is "select", which decides per agent in the program. A resumed run
    reads its restored replay's size once (``keep_schedule``, for either loop), so it calls the programs the uninterrupted
    run called at that episode: bitwise equal to it even where select and always round apart."""

    def __init__(self, env_steps, warmup_steps: int, n_envs: int):
        steps = np.asarray(env_steps).reshape(-1)
        self.steps = int(steps[0]) if steps.size and np.all(steps == steps[0]) else None
        self.warmup, self.n_envs, self.nonempty = warmup_steps, n_envs, False

    def next(self) -> str:
        """The coming step's mode; counts the step."""
        if self.steps is None:
            return "select"
        self.steps += self.n_envs
        if self.steps < self.warmup:
            return "never"
        return "always" if self.nonempty else "select"

    def chunk(self, steps: int) -> str:
        """The mode of one call of ``steps`` steps of each environment (a chunk's episodes, all in one
        program); counts them. "never" where the last step's count is still in the warm-up,
        "always" where the first step's has reached it and the replay is known non-empty; else
        "select". Each step's flag is then the one :meth:`next` would give it."""
        if self.steps is None:
            return "select"
        first, last = self.steps + self.n_envs, self.steps + steps * self.n_envs
        self.steps = last
        if last < self.warmup:
            return "never"
        return "always" if first >= self.warmup and self.nonempty else "select"

    def saw(self, replay_size):
        """An episode's ``replay_size`` metric (one per agent, or per agent and episode); read, a host
        sync, only until it has shown every agent's replay non-empty."""
        self.nonempty = self.nonempty or bool(np.all(np.asarray(replay_size) > 0))


def training_loop(config: TrainConfig) -> Callable:
    """The loop that trains ``config``: ``run_jitted`` (the mjx backend's chunks, or the cpu backend's
    with ``cpu_loop="jit"``) or ``run_host`` (the cpu backend's host loop); both take
    ``(config, on_chunk, ts, done, pipeline=None, mesh=None, learner=None, rounds=None)``."""
    return run_jitted if jitted_loop(config) else run_host


def keep_schedule(config: TrainConfig, ts, done: int, learner, mesh) -> KeepSchedule:
    schedule = KeepSchedule(ts.env_steps, config.warmup_steps, config.num_envs)
    if done:  # resumed: the schedule starts where the straight run's was, so both call the same programs
        schedule.saw(jax.jit(vmap_seeds(learner.replay_size, mesh))(ts))
    return schedule


def run_host(config: TrainConfig, on_chunk: Callable, ts, done: int, pipeline=None, mesh=None, learner=None, rounds=None):
    """As :func:`run_jitted`, for the cpu backend's host loop: each step MuJoCo C for every agent
    (``PandaCpuEnv.step_many``) between a jitted act and a jitted learner call (:func:`learner_call`)."""
    env = envs.from_config(config.env)
    learner = make_learner(config, env.observation_size, pipeline) if learner is None else learner
    # The training state is donated: without it every call would copy the whole replay buffer.
    v = lambda f: jax.jit(vmap_seeds(f, mesh), donate_argnums=0)  # noqa: E731
    episode_keys, end_episode = v(learner.episode_keys), v(learner.end_episode)
    # One program, store then update: it writes the replay in place at any seed count (the split
    # into two, session 12's workaround for a copy at one seed, is no faster since that copy is
    # gone: benchmarks/results/cpu_update_session13.md).
    calls = {keep: learner_call(learner, mesh, keep) for keep in KEEP}  # each compiled at its first use
    schedule = keep_schedule(config, ts, done, learner, mesh)
    every = gail_every(config, pipeline)
    chunk = chunk_length(config, every)

    def act_one(ts, obs, key):
        k_act, k_learn = jax.random.split(key)  # the same split as the MJX loop's step
        return learner.act(ts, obs, k_act), k_learn

    act = jax.jit(vmap_seeds(act_one, mesh))

    seeds, length = config.seeds, config.env.episode_length
    reset_kwargs = reset_kwargs_of(config)
    pending = []
    while done < config.episodes:
        ts, reset_keys, step_keys = episode_keys(ts)
        # The step's host-side assembly in numpy: as eager jax ops (stack, slice, zeros) it cost
        # about 2.7 ms a step on a 2-core CPU, the environment step's own time (benchmarks/NOTES.md).
        reset_keys, step_keys = np.asarray(reset_keys), np.asarray(step_keys)
        # The agents' states as one batch: each jitted part of the env step runs once for all of them.
        states = stack_states([env.reset(reset_keys[s, 0], **reset_kwargs(s)) for s in range(seeds)])
        infos = []
        for t in range(length):
            obs = states.obs[:, None]
            action, k_learn = act(ts, obs, step_keys[:, t])
            # A non-finite action (the agent has gone NaN) steps as zero here, as the MJX env does;
            # the numerical guard reports it at the chunk boundary and stops the run.
            action_np = np.nan_to_num(np.asarray(action, np.float64), nan=0.0, posinf=0.0, neginf=0.0)
            states = env.step_many(states, action_np[:, 0])
            reward = states.reward[:, None]
            learn = calls[schedule.next()]
            ts, info = learn(ts, Transition(obs, action, reward, states.obs[:, None], np.zeros_like(reward)), k_learn)
            infos.append(info)
        final = {k: v[:, None] for k, v in states.metrics.items()}
        infos = jax.tree.map(lambda *x: jnp.stack(x, axis=1), *infos)
        ts, m = end_episode(ts, final, infos)
        schedule.saw(m["replay_size"])
        pending.append(m)
        done += 1
        if every and done % every == 0:  # the same schedule as the MJX loop's blocks
            ts, _ = rounds(ts, 1)
        if len(pending) == chunk or done == config.episodes:
            metrics = jax.tree.map(lambda *x: jnp.stack(x, axis=1), *pending)
            n, pending = len(pending), []
            if on_chunk(done, n, ts, metrics):
                break
    return ts
