"""The CPU backend's two ways to train (``TrainConfig.cpu_loop``).

- ``"host"`` (:func:`run_host`): MuJoCo C stepped from Python, every agent's state in one batch
  (``PandaCpuEnv.step_many``), between a jitted act and a jitted learner call (:func:`learner_call`).
  The reference: MuJoCo C for every kinematic quantity, and programs that JAX's compilation cache
  keeps, so a short run starts fast.
- ``"jit"`` (:func:`jit_episodes`): the MJX backend's chunks around the jittable CPU env
  (``envs/callback_env.py``: MuJoCo C's physics through one host callback a step), one program a
  chunk. Faster once compiled; its programs hold a host callback, which JAX's cache does not keep.

Both keep a step's updates as :class:`KeepSchedule` decides on the host, so that past the warm-up
no program holds a select over the whole agent state.
"""

from __future__ import annotations

import functools
import json
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from netm_jax import config_io, envs, sharding, xla_flags
from netm_jax.agents.base import Transition
from netm_jax.chunks import chunk_length
from netm_jax.envs.cpu_env import stack_states
from netm_jax.gail.rounds import gail_every
from netm_jax.learner import KEEP, make_learner
from netm_jax.sharding import vmap_seeds
from netm_jax.train import make_env, make_episodes, reset_kwargs_of
from netm_jax.train_config import TrainConfig


class KeepSchedule:
    """Which learner call a CPU-loop step makes (:data:`netm_jax.learner.KEEP`), decided on the host so
    that past the warm-up the program holds no select over the agent state (``learner_call``).

    A step keeps its updates where its agents' env steps, counted after it, reach the warm-up and
    the replay has something to draw from. The host counts the env steps (every agent steps
    together, so their counts are equal; where they are not, every step is "select"), and it knows
    the replay is non-empty once an episode's metrics said so for every agent: no mechanism's
    ``replay_size`` falls (it counts ring buffers and pools, whose adds take ``min(size + n,
    capacity)``, and NETM's expert pool, which a GAIL round only adds to). Until
    then a step past the warm-up is "select", which decides per agent in the program. A resumed run
    reads its restored replay's size once (:func:`keep_schedule`, for either loop), so it calls the programs
    the uninterrupted run called at that episode: bitwise equal to it even where select and always round apart."""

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


def keep_schedule(config: TrainConfig, ts, done: int, learner, mesh) -> KeepSchedule:
    schedule = KeepSchedule(ts.env_steps, config.warmup_steps, config.num_envs)
    if done:  # resumed: the schedule starts where the straight run's was, so both call the same programs
        schedule.saw(jax.jit(vmap_seeds(learner.replay_size, mesh))(ts))
    return schedule


def learner_call(learner, mesh=None, keep: str = "select"):
    """The host loop's per-step learner call ``(ts, transitions, key) -> (ts, info)``: ``learn``
    (the add, then the updates, kept as ``keep`` says) as one program, vmapped over seeds, jitted,
    the state donated, compiled with :func:`netm_jax.xla_flags.learner_compiler_options`."""
    # seed_mesh's devices are the default backend's, so that backend is the learner's platform.
    return jax.jit(
        vmap_seeds(functools.partial(learner.learn, keep=keep), mesh),
        donate_argnums=0,
        compiler_options=xla_flags.learner_compiler_options(jax.default_backend()),
    )


# JAX's persistent cache does not keep programs that hold a host callback, so the process keeps the jitted
# loop's: a second run of one config in a process (a resume, a notebook's rerun) calls the programs the
# first compiled. Its env steps from its state alone (a scratch MjData loaded each step), so a program
# serves any run of its config. Keyed by the config and the mesh's devices, the last KEEP_PROGRAMS kept;
# not for NETM, whose programs close over the run's demonstrations.
KEEP_PROGRAMS = 4
_PROGRAMS: dict = {}


def _programs_key(config: TrainConfig, mesh) -> tuple:
    devices = None if mesh is None else tuple(d.id for d in mesh.devices.flat)
    return json.dumps(config_io.to_dict(config), sort_keys=True), devices


def jit_episodes(config: TrainConfig, ts, done: int, pipeline, mesh, learner):
    """(``episodes(ts, k) -> (ts, metrics)``, the schedule it keeps by) for ``cpu_loop="jit"``: each call's
    program keeps its updates as the host loop's steps do, a whole call at a time, one program per
    :data:`~netm_jax.learner.KEEP` mode, each compiled at its first use in the process (``_PROGRAMS``).
    On a CPU a program compiles in seconds, and the select over the agent state costs 5-17 % of a step
    (the mjx backend on a GPU keeps one program: its compile is a minute, a large part of a protocol run).
    Compiled as the host loop's learner calls are, with XLA's fusion emitters on: the callback env has no
    MJX kinematics, whose trap on the CPU needs them off."""
    key = _programs_key(config, mesh) if pipeline is None else None
    programs = _PROGRAMS.pop(key, None)
    if programs is None:
        env, options = make_env(config), xla_flags.learner_compiler_options(jax.default_backend())
        programs = {
            keep: sharding.jit_chunk(make_episodes(config, env, pipeline, learner, keep)[1], mesh, options)
            for keep in KEEP
        }
    if key is not None:
        _PROGRAMS[key] = programs  # the newest last
        while len(_PROGRAMS) > KEEP_PROGRAMS:
            _PROGRAMS.pop(next(iter(_PROGRAMS)))
    schedule = keep_schedule(config, ts, done, learner, mesh)

    def episodes(ts, k):
        return programs[schedule.chunk(k * config.env.episode_length)](ts, k)

    return episodes, schedule


def _run_episode(config, env, calls, act, schedule, ts, step_keys, states):
    """One episode of the host loop from ``states`` (the agents' env states as one batch): (ts, final env
    metrics, the steps' infos stacked)."""
    infos = []
    for t in range(config.env.episode_length):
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
    return ts, final, jax.tree.map(lambda *x: jnp.stack(x, axis=1), *infos)


def run_host(
    config: TrainConfig, on_chunk: Callable, ts, done: int, pipeline=None, mesh=None, learner=None, rounds=None
):
    """Episodes ``done`` to ``config.episodes`` on the cpu backend's host loop, ``on_chunk(done, n, ts,
    metrics)`` after each chunk (stops where it returns true), NETM's GAIL round (``rounds``) after every
    ``gail.every`` episodes as the jitted loop's blocks have it. Returns the final state."""
    env = envs.from_config(config.env)
    learner = make_learner(config, env.observation_size, pipeline) if learner is None else learner

    def jit_seeds(f):  # the training state is donated: without it every call would copy the whole replay buffer
        return jax.jit(vmap_seeds(f, mesh), donate_argnums=0)

    episode_keys, end_episode = jit_seeds(learner.episode_keys), jit_seeds(learner.end_episode)
    calls = {keep: learner_call(learner, mesh, keep) for keep in KEEP}  # each compiled at its first use
    schedule = keep_schedule(config, ts, done, learner, mesh)
    every = gail_every(config, pipeline)
    chunk = chunk_length(config, every)

    def act_one(ts, obs, key):
        k_act, k_learn = jax.random.split(key)  # the same split as the MJX loop's step
        return learner.act(ts, obs, k_act), k_learn

    act = jax.jit(vmap_seeds(act_one, mesh))
    reset_kwargs = reset_kwargs_of(config)
    pending = []
    while done < config.episodes:
        ts, reset_keys, step_keys = episode_keys(ts)
        # The step's host-side assembly in numpy: as eager jax ops (stack, slice, zeros) it cost
        # about as much as the environment step itself on a 2-core CPU.
        reset_keys, step_keys = np.asarray(reset_keys), np.asarray(step_keys)
        # The agents' states as one batch: each jitted part of the env step runs once for all of them.
        states = stack_states([env.reset(reset_keys[s, 0], **reset_kwargs(s)) for s in range(config.seeds)])
        ts, final, infos = _run_episode(config, env, calls, act, schedule, ts, step_keys, states)
        ts, m = end_episode(ts, final, infos)
        schedule.saw(m["replay_size"])
        pending.append(m)
        done += 1
        if every and done % every == 0:  # the same schedule as the jitted loop's blocks
            ts, _ = rounds(ts, 1)
        if len(pending) == chunk or done == config.episodes:
            metrics = jax.tree.map(lambda *x: jnp.stack(x, axis=1), *pending)
            n, pending = len(pending), []
            if on_chunk(done, n, ts, metrics):
                break
    return ts
