"""The learner: one run's training state and the pure functions that advance it, one step's data at a time.

    learner = make_learner(config, obs_size, pipeline)      # pipeline: NETM's (gail.pipeline.for_run), or None
    ts = learner.init(key, seed_index)                      # agent, replay, keys, counters (one agent)
    ts, reset_keys, step_keys = learner.episode_keys(ts)
    actions = learner.act(ts, obs, key)                     # uniform random during the warm-up
    ts, info = learner.learn(ts, transitions, key)          # store, then updates_per_step updates
    ts, metrics = learner.end_episode(ts, env_metrics, infos)

The jitted loop (:mod:`netm_jax.train`) composes these inside ``lax.scan``; the CPU backend's host
loop (:mod:`netm_jax.cpu_loop`) calls the same functions from Python around MuJoCo C steps, with the
same keys, so both backends train the same way. :class:`StepParts` splits ``learn`` further, for a
program that acts and updates several learners' agents as one batch (:mod:`netm_jax.lockstep`).
"""

from __future__ import annotations

from typing import Any, NamedTuple, Optional

import jax
import jax.numpy as jnp
from flax import struct

from netm_jax import agents, config_io, replay
from netm_jax.agents.base import Transition
from netm_jax.replay.base import EpisodeEnd
from netm_jax.train_config import TrainConfig

EPISODE_METRICS = ("reward", "accuracy", "safe_rate", "success", "critic_loss", "actor_loss", "temperature", "updates")
# Numerical guard flags (1.0 where the episode saw a non-finite value), checked by the host loop.
NONFINITE = ("nonfinite_reward", "nonfinite_obs", "nonfinite_loss", "nonfinite_params")
LOSSES = ("critic_loss", "actor_loss", "temperature")  # what a step's info keeps of its updates' info
# Whether a step's updates are kept (``Learner.learn``'s ``keep``): "select" decides it per agent
# inside the program (past the warm-up, with a pool to draw from); "always" and "never" are the
# caller's word for it, for every agent, when it knows: the CPU loop, which counts the warm-up's
# steps on the host. They compute what "select" computes when its flag is everywhere true or
# false, without the select over the whole agent state (it reads and writes every parameter and
# Adam moment: on a 2-core CPU 11-17 % of an 8-agent call) and, for "never", without the update.
KEEP = ("select", "always", "never")


@struct.dataclass
class TrainState:
    agent: Any
    replay: Any
    key: jax.Array
    env_steps: jax.Array  # int32, per agent, all of its envs counted
    episode: jax.Array  # int32 episodes finished
    seed_index: jax.Array  # int32 position among the run's seeds (for diagnostics)
    gail: Any = None  # NETM: the expert pipeline's state (gail.pipeline.GailState); None otherwise


class StepParts(NamedTuple):
    """``learn``'s pieces, each on one agent, for a program that runs several learners' agents as one
    batch (:mod:`netm_jax.lockstep`): learners with equal ``share`` act and update through one
    ``vmap`` of the first one's ``act`` and ``agent_update`` over all their agents."""

    share: str  # the learner's algorithm, agent config, batch, updates a step, warm-up, envs and action box
    updates_per_step: int
    act: Any  # (agent state, env_steps, obs (num_envs, O), key) -> actions (num_envs, 3)
    begin_update: Any  # TrainState after store -> (TrainState with the step's env steps counted, keep-updates flag)
    draw: Any  # (replay, key) -> (replay, batch, weights, sample_info): one update's batch
    agent_update: Any  # (agent state, batch, weights, keep flag) -> (agent state, info): kept only where the flag is
    after_update: Any  # (replay, sample_info, update info, keep flag) -> replay (PER's priorities)
    step_info: Any  # (losses, leading axis the step's updates, keep flag, guard flags) -> the step's info


class Learner(NamedTuple):
    init: Any  # (key, seed index=0, demos=None) -> TrainState
    episode_keys: Any  # TrainState -> (TrainState, reset keys (num_envs,), step keys (T,))
    act: Any  # (TrainState, obs (num_envs, O), key) -> actions (num_envs, 3)
    learn: Any  # (TrainState, Transition (num_envs, ...), key, keep="select") -> (TrainState, step info); keep: KEEP
    end_episode: Any  # (TrainState, final env metrics, per-step infos) -> (TrainState, episode metrics)
    # NETM: one GAIL round filling M_e, on the two parts it changes: (GAIL state, M_e) -> (GAIL
    # state, M_e); None otherwise. The jitted rounds take the parts alone (gail.rounds), so NETM runs
    # of one pipeline compile one program whatever their learner (a lockstep grid's NETM-DDPG and NETM-SAC).
    gail_round_parts: Any = None
    store: Any = None  # (TrainState, Transition) -> (TrainState, guard flags): learn's first half
    update: Any = None  # (TrainState, guard flags, key, keep="select") -> (TrainState, step info): learn's second half
    parts: Optional[StepParts] = None  # learn's pieces (lockstep.py)
    replay_size: Any = (
        None  # TrainState -> transitions a batch can draw from (begin_update; a resumed CPU run's KeepSchedule)
    )


def _all_finite(tree):
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating)]
    return jnp.all(jnp.stack(leaves))


def _make_init(config: TrainConfig, agent, mech, obs_size: int, pipeline):
    cfg_env = config.env
    low, high = jnp.asarray(cfg_env.action_low), jnp.asarray(cfg_env.action_high)

    def init(key, seed_index=0, demos=None) -> TrainState:
        """``demos``: NETM's demonstrations as an argument (``pipeline.demos``), so the program
        does not hold them; None: the pipeline's own, compiled in."""
        k_agent, k_loop = jax.random.split(key)
        agent_state = agent.init(k_agent, obs_size, cfg_env.action_size, config.agent, low, high)
        obs = jnp.zeros(obs_size)
        example = Transition(obs, jnp.zeros(3), jnp.zeros(()), obs, jnp.zeros(()))
        zero = jnp.zeros((), jnp.int32)
        # The pipeline's key is derived from the seed's, apart from the learner's own stream.
        # A scenario sweep's agent gets its group's demonstrations and scenario (group 0 otherwise).
        group = seed_index // config.per_group() if config.scenario_sweep else 0
        g = None if pipeline is None else pipeline.init(jax.random.fold_in(key, 0x6A11), group, demos)
        return TrainState(
            agent=agent_state,
            replay=mech.init(example, seed_index),
            key=k_loop,
            env_steps=zero,
            episode=zero,
            seed_index=jnp.asarray(seed_index, jnp.int32),
            gail=g,
        )

    return init


def _poisons(config: TrainConfig, where: str) -> bool:
    """Whether TrainConfig.debug_nan_* poisons ``where`` (decided when tracing: a run without it traces
    the same program as before the option existed)."""
    return config.debug_nan_seed >= 0 and config.debug_nan_in == where


def _poisoned(config: TrainConfig, ts: TrainState):
    """Whether TrainConfig.debug_nan_* poisons this seed's current episode."""
    return (ts.seed_index == config.debug_nan_seed) & (ts.episode + 1 >= config.debug_nan_episode)


def _poison_float(config: TrainConfig, ts: TrainState, x):
    if not jnp.issubdtype(x.dtype, jnp.floating):
        return x
    return jnp.where(_poisoned(config, ts), jnp.nan, x)


def _make_store(config: TrainConfig, mech):
    def store(ts: TrainState, transitions: Transition):
        """One env step's transitions into the replay; the step's guard flags beside."""
        for field in ("reward", "obs"):
            if not _poisons(config, field):
                continue
            bad = jnp.where(_poisoned(config, ts), jnp.nan, getattr(transitions, field))
            transitions = transitions.replace(**{field: bad})
        # The guard's flags: one reduction per step, no host sync (the host reads them per chunk).
        guard = {
            "nonfinite_reward": ~jnp.all(jnp.isfinite(transitions.reward)),
            "nonfinite_obs": ~(jnp.all(jnp.isfinite(transitions.obs)) & jnp.all(jnp.isfinite(transitions.next_obs))),
        }
        with jax.named_scope("replay_add"):
            return ts.replace(replay=mech.add_step(ts.replay, transitions)), guard

    return store


def _make_step_parts(config: TrainConfig, agent, mech, obs_size: int, replay_size) -> StepParts:
    cfg_env, n_envs = config.env, config.num_envs
    low, high = jnp.asarray(cfg_env.action_low), jnp.asarray(cfg_env.action_high)

    def act_agent(agent_state, env_steps, obs, key):
        k_act, k_rand = jax.random.split(key)
        policy = agent.act(agent_state, obs, k_act, True)
        random = jax.random.uniform(k_rand, policy.shape, minval=low, maxval=high)
        return jnp.where(env_steps < config.warmup_steps, random, policy)

    def begin_update(ts: TrainState):
        """The step's env steps counted; whether its updates are kept: past the warm-up, and with a pool
        to draw from (NTM/NETM hold the running episode in a cache, not in a pool: with a warm-up
        shorter than the first episode their pools are still empty and a batch would be all zeros)."""
        env_steps = ts.env_steps + n_envs
        do = (env_steps >= config.warmup_steps) & (replay_size(ts) > 0)
        return ts.replace(env_steps=env_steps), do

    def draw(replay_state, key):
        with jax.named_scope("replay_sample"):
            return mech.sample(replay_state, key, config.batch_size)

    def agent_update(agent_state, batch, weights, do):
        # No lax.cond around the updates: under vmap it becomes a select over its whole operand,
        # the replay buffer included (a full copy of up to 1e6 transitions every step). The
        # updates always run and their results are kept only past the warm-up; the waste is the
        # warm-up's share of training (1 % at the paper's protocol).
        with jax.named_scope("agent_update"):
            new_agent, info = agent.update(agent_state, batch, weights)
            return jax.tree.map(lambda n, o: jnp.where(do, n, o), new_agent, agent_state), info

    def after_update(replay_state, sample_info, info, do):
        with jax.named_scope("replay_after_update"):
            return mech.after_update(replay_state, sample_info, info, do)

    def step_info(losses, do, guard):
        """One step's info from its updates' losses (leading axis: the step's updates; None without updates)."""
        if config.updates_per_step == 0:
            z = jnp.zeros(())
            return {**{k: z for k in LOSSES}, "updated": z, **guard}
        info = jax.tree.map(lambda x: jnp.where(do, jnp.mean(x), 0.0), losses)
        return {**info, "updated": do.astype(jnp.float32), **guard}

    # What two learners must agree on for one vmapped act and update to serve both (lockstep.py).
    share = repr(
        (
            config.agent.algo,
            config_io.to_dict(config.agent),
            obs_size,
            config.batch_size,
            config.updates_per_step,
            config.warmup_steps,
            n_envs,
            tuple(cfg_env.action_low),
            tuple(cfg_env.action_high),
        )
    )
    return StepParts(
        share, config.updates_per_step, act_agent, begin_update, draw, agent_update, after_update, step_info
    )


def _make_update(config: TrainConfig, agent, parts: StepParts):
    def update(ts: TrainState, guard, key, keep: str = "select"):
        """The step's gradient updates from the replay as it stands (after ``store``); ``keep``:
        one of :data:`KEEP` ("always"/"never" only where the caller knows the flag's value)."""
        if keep not in KEEP:
            raise ValueError(f"keep must be one of {KEEP}, got {keep!r}")
        ts, do = parts.begin_update(ts)
        if keep != "select":
            do = jnp.asarray(keep == "always")
        if config.updates_per_step == 0:
            return ts, parts.step_info(None, do, guard)

        def one(carry, k):
            agent_state, r = carry
            # The draw runs whatever ``keep`` says: it advances the mechanism's state (PER's
            # sample count, which anneals beta) during the warm-up too.
            r, batch, weights, sample_info = parts.draw(r, k)
            if keep == "never":  # the update's info as zeros: what the flag masks it to
                _, shapes = jax.eval_shape(agent.update, agent_state, batch, weights)
                info = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)
            elif keep == "always":
                with jax.named_scope("agent_update"):
                    agent_state, info = agent.update(agent_state, batch, weights)
            else:
                agent_state, info = parts.agent_update(agent_state, batch, weights, do)
            return (agent_state, parts.after_update(r, sample_info, info, do)), {k2: info[k2] for k2 in LOSSES}

        (agent_state, rep), losses = jax.lax.scan(
            one, (ts.agent, ts.replay), jax.random.split(key, config.updates_per_step)
        )
        return ts.replace(agent=agent_state, replay=rep), parts.step_info(losses, do, guard)

    return update


def _make_end_episode(config: TrainConfig, mech, pipeline):
    n_envs = config.num_envs

    def end_episode(ts: TrainState, final_metrics, infos):
        n_up = jnp.sum(infos["updated"])

        def mean_up(x):
            return jnp.sum(x * infos["updated"]) / jnp.maximum(n_up, 1.0)

        actor_loss, critic_loss = mean_up(infos["actor_loss"]), mean_up(infos["critic_loss"])
        if _poisons(config, "loss"):
            critic_loss = jnp.where(_poisoned(config, ts), jnp.nan, critic_loss)
        if _poisons(config, "params"):
            ts = ts.replace(agent=jax.tree.map(lambda x: _poison_float(config, ts, x), ts.agent))
        episode = EpisodeEnd(
            success=final_metrics["success"] > 0.5,
            episode_return=final_metrics["episode_reward"],
            actor_loss=jnp.broadcast_to(actor_loss, (n_envs,)),
        )
        if pipeline is not None:  # before the episode cache is routed (and emptied)
            ts = ts.replace(gail=pipeline.add_learner_successes(ts.gail, ts.replay.cache.data, episode.success))
        ts = ts.replace(replay=mech.end_episode(ts.replay, episode), episode=ts.episode + 1)
        out = {
            "reward": jnp.mean(final_metrics["episode_reward"]),
            "accuracy": jnp.mean(final_metrics["accuracy"]),
            "safe_rate": jnp.mean(final_metrics["safe_rate"]),
            "success": jnp.mean(final_metrics["success"]),
            "critic_loss": critic_loss,
            "actor_loss": actor_loss,
            "temperature": infos["temperature"][-1],
            "updates": n_up * config.updates_per_step,
            "nonfinite_reward": jnp.any(infos["nonfinite_reward"]).astype(jnp.float32),
            "nonfinite_obs": jnp.any(infos["nonfinite_obs"]).astype(jnp.float32),
            "nonfinite_loss": (~(jnp.isfinite(critic_loss) & jnp.isfinite(actor_loss))).astype(jnp.float32),
            "nonfinite_params": (~_all_finite(ts.agent)).astype(jnp.float32),
        }
        out.update({k: jnp.asarray(v, jnp.float32) for k, v in mech.stats(ts.replay).items()})
        if pipeline is not None:
            out.update({k: jnp.asarray(v, jnp.float32) for k, v in pipeline.stats(ts.gail).items()})
        return ts, out

    return end_episode


def make_learner(config: TrainConfig, obs_size: int, pipeline=None) -> Learner:
    """``pipeline``: NETM's expert pipeline (:func:`netm_jax.gail.pipeline.for_run`), or None."""
    n_envs, length = config.num_envs, config.env.episode_length
    agent = agents.get(config.agent.algo)
    total_samples = config.episodes * length * config.updates_per_step
    alphas = tuple(g["alpha_per"] for g in config.group_labels()) if config.replay.alpha_per_sweep else ()
    mech = replay.make(config.replay_allocated(), n_envs, length, total_samples, config.per_group(), alphas)

    def replay_size(ts: TrainState):
        """Transitions a batch can draw from (the replay's "replay_size" stat)."""
        return mech.stats(ts.replay)["replay_size"]

    def episode_keys(ts: TrainState):
        key, k_reset, k_steps = jax.random.split(ts.key, 3)
        return ts.replace(key=key), jax.random.split(k_reset, n_envs), jax.random.split(k_steps, length)

    parts = _make_step_parts(config, agent, mech, obs_size, replay_size)
    store, update = _make_store(config, mech), _make_update(config, agent, parts)

    def act(ts: TrainState, obs, key):
        return parts.act(ts.agent, ts.env_steps, obs, key)

    def learn(ts: TrainState, transitions: Transition, key, keep: str = "select"):
        # One program: the add writes the buffer in place, one seed included (ring_buffer.add's
        # note; tests/test_train.py checks the compiled program for copies).
        ts, guard = store(ts, transitions)
        return update(ts, guard, key, keep)

    return Learner(
        _make_init(config, agent, mech, obs_size, pipeline),
        episode_keys,
        act,
        learn,
        _make_end_episode(config, mech, pipeline),
        store=store,
        update=update,
        parts=parts,
        replay_size=replay_size,
        gail_round_parts=None if pipeline is None else pipeline.round,
    )
