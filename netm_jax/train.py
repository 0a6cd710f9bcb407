"""The training loop: pure, jitted, vmapped across seeds (PureJaxRL / Brax style).

    train = make_train(config)                     # the mjx backend, or the cpu backend with cpu_loop="jit"
    final, metrics = jax.jit(jax.vmap(train))(jax.random.split(key, seeds))

One episode is a ``lax.scan`` over its 100 steps; each step the agent acts (uniform random
actions during the warm-up), the ``num_envs`` environments step, the replay mechanism takes the
transitions, and ``updates_per_step`` gradient updates run (a nested ``lax.scan``) once the
warm-up is over. Episodes are scanned in chunks by :func:`make_chunk`, so a thin host loop
(:mod:`netm_jax.runner`) can print progress, write metrics and stop early between chunks.

The learner's pieces (:class:`Learner`) are pure functions of the training state and one step's
data; the MJX loop composes them inside ``lax.scan``, and the CPU-backend loop
(:mod:`netm_jax.runner`) calls the same pieces from Python around MuJoCo C steps, with the same
keys, so both backends train the same way.
"""

from __future__ import annotations

import sys
from typing import Any, NamedTuple, Optional

import jax
import jax.numpy as jnp
from flax import struct

from netm_jax import agents, config_io, envs, gail_pipeline, replay
from netm_jax.agents.base import Transition
from netm_jax.replay.base import EpisodeEnd
from netm_jax.train_config import TrainConfig

EPISODE_METRICS = ("reward", "accuracy", "safe_rate", "success", "critic_loss", "actor_loss", "temperature", "updates")
# Numerical guard flags (1.0 where the episode saw a non-finite value), checked by the host loop.
NONFINITE = ("nonfinite_reward", "nonfinite_obs", "nonfinite_loss", "nonfinite_params")


@struct.dataclass
class TrainState:
    agent: Any
    replay: Any
    key: jax.Array
    env_steps: jax.Array  # int32, per agent, all of its envs counted
    episode: jax.Array  # int32 episodes finished
    seed_index: jax.Array  # int32 position among the run's seeds (for diagnostics)
    gail: Any = None  # NETM: the expert pipeline's state (gail_pipeline.GailState); None otherwise


LOSSES = ("critic_loss", "actor_loss", "temperature")  # what a step's info keeps of its updates' info
# Whether a step's updates are kept (``Learner.learn``'s ``keep``): "select" decides it per agent
# inside the program (past the warm-up, with a pool to draw from); "always" and "never" are the
# caller's word for it, for every agent, when it knows: the CPU loop, which counts the warm-up's
# steps on the host. They compute what "select" computes when its flag is everywhere true or
# false, without the select over the whole agent state (it reads and writes every parameter and
# Adam moment: on a 2-core CPU 11-17 % of an 8-agent call, benchmarks/results/cpu_update_keep.md)
# and, for "never", without the update.
KEEP = ("select", "always", "never")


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
    # state, M_e); None otherwise. On a whole state: gail_round(learner, ts). The jitted rounds take
    # the parts alone (gail_rounds), so NETM runs of one pipeline compile one program whatever their
    # learner (a lockstep grid's NETM-DDPG and NETM-SAC).
    gail_round_parts: Any = None
    store: Any = None  # (TrainState, Transition) -> (TrainState, guard flags): learn's first half
    update: Any = None  # (TrainState, guard flags, key, keep="select") -> (TrainState, step info): learn's second half
    parts: Optional[StepParts] = None  # learn's pieces (lockstep.py)
    replay_size: Any = None  # TrainState -> transitions a batch can draw from (begin_update's check; a resumed CPU run's KeepSchedule)


def make_pipeline(config: TrainConfig, placeholder_demos: bool = False) -> Optional[gail_pipeline.Pipeline]:
    """NETM's GAIL pipeline (generator in the MJX env, whatever the learner's backend), or None
    for the other mechanisms, or when the demonstrations fail and ``gail.fallback`` is "ntm".
    ``placeholder_demos``: zeros of the demonstrations' shape instead of the expert's (or the file's)
    episodes, for a program that only lowers the learner's episodes (``netm_jax.precompile``)."""
    if config.replay.name != "netm":
        return None
    from netm_jax import demos as demos_lib
    from netm_jax.validation import ConfigError

    g = config.gail
    # The generator's env, and the expert's: MJX whatever the learner's backend. A scenario sweep
    # gets each scenario's demonstrations, and its generators play their group's scenario.
    scenarios = config.scenario_sweep or (config.env.scenario,)
    expert_envs = {sc: envs.from_config(config.env.replace(backend="mjx", scenario=sc)) for sc in dict.fromkeys(scenarios)}
    try:
        if placeholder_demos and not g.demos:  # a file is read as it is: its shapes are its own
            per_scenario = {sc: demos_lib.placeholder(e.cfg, e.observation_size, tried=g.demo_episodes) for sc, e in expert_envs.items()}
        elif g.demos:
            per_scenario = {sc: demos_lib.load(g.demos, e.cfg) for sc, e in expert_envs.items()}
        else:
            first = expert_envs[scenarios[0]]  # its reset takes each scenario's flag: one rollout program for all
            per_scenario = demos_lib.generate_scenarios(first.cfg, list(expert_envs), g.demo_episodes, config.seed, first)
    except ConfigError as err:
        if g.fallback != "ntm":
            raise
        print(f"netm: {err}; gail.fallback='ntm': training without GAIL, M_e stays empty (NTM)", file=sys.stderr)
        return None
    groups = [label["scenario"] for label in config.group_labels()]  # one group, the env's scenario, without a sweep
    demos = [per_scenario[sc] for sc in groups]
    sweep = bool(config.scenario_sweep)
    return gail_pipeline.make(g, config.agent, expert_envs[config.env.scenario], demos if sweep else demos[0], config.batch_size,
                              dynamic=[sc == "dynamic" for sc in groups] if sweep else None)  # fmt: skip


def make_learner(config: TrainConfig, obs_size: int, pipeline: Optional[gail_pipeline.Pipeline] = None) -> Learner:
    """``pipeline``: NETM's expert pipeline (from :func:`make_pipeline`), or None."""
    cfg_env, n_envs = config.env, config.num_envs
    agent = agents.get(config.agent.algo)
    total_samples = config.episodes * cfg_env.episode_length * config.updates_per_step
    alphas = tuple(g["alpha_per"] for g in config.group_labels()) if config.replay.alpha_per_sweep else ()
    mech = replay.make(config.replay, n_envs, cfg_env.episode_length, total_samples, config.per_group(), alphas)
    low, high = jnp.asarray(cfg_env.action_low), jnp.asarray(cfg_env.action_high)
    length = cfg_env.episode_length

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
        return TrainState(agent=agent_state, replay=mech.init(example, seed_index), key=k_loop, env_steps=zero, episode=zero,
                          seed_index=jnp.asarray(seed_index, jnp.int32), gail=g)  # fmt: skip

    def episode_keys(ts: TrainState):
        key, k_reset, k_steps = jax.random.split(ts.key, 3)
        return ts.replace(key=key), jax.random.split(k_reset, n_envs), jax.random.split(k_steps, length)

    def act_agent(agent_state, env_steps, obs, key):
        k_act, k_rand = jax.random.split(key)
        policy = agent.act(agent_state, obs, k_act, True)
        random = jax.random.uniform(k_rand, policy.shape, minval=low, maxval=high)
        return jnp.where(env_steps < config.warmup_steps, random, policy)

    def act(ts: TrainState, obs, key):
        return act_agent(ts.agent, ts.env_steps, obs, key)

    def store(ts: TrainState, transitions: Transition):
        """One env step's transitions into the replay; the step's guard flags beside."""
        if config.debug_nan_seed >= 0:
            poison = (ts.seed_index == config.debug_nan_seed) & (ts.episode + 1 >= config.debug_nan_episode)
            transitions = transitions.replace(reward=jnp.where(poison, jnp.nan, transitions.reward))
        # The guard's flags: one reduction per step, no host sync (the host reads them per chunk).
        guard = {
            "nonfinite_reward": ~jnp.all(jnp.isfinite(transitions.reward)),
            "nonfinite_obs": ~(jnp.all(jnp.isfinite(transitions.obs)) & jnp.all(jnp.isfinite(transitions.next_obs))),
        }
        with jax.named_scope("replay_add"):
            return ts.replace(replay=mech.add_step(ts.replay, transitions)), guard

    def replay_size(ts: TrainState):
        """Transitions a batch can draw from (the replay's "replay_size" stat)."""
        return mech.stats(ts.replay)["replay_size"]

    def begin_update(ts: TrainState):
        """The step's env steps counted; whether its updates are kept: past the warm-up, and with a pool
        to draw from (NTM/NETM hold the running episode in a cache, not in a pool: with a warm-up
        shorter than the first episode their pools are still empty and a batch would be all zeros)."""
        env_steps = ts.env_steps + n_envs
        do = (env_steps >= config.warmup_steps) & (replay_size(ts) > 0)
        return ts.replace(env_steps=env_steps), do

    def draw(replay, key):
        with jax.named_scope("replay_sample"):  # labels for benchmarks/kernel_census.py
            return mech.sample(replay, key, config.batch_size)

    def agent_update(agent_state, batch, weights, do):
        # No lax.cond around the updates: under vmap it becomes a select over its whole operand,
        # the replay buffer included (a full copy of up to 1e6 transitions every step). The
        # updates always run and their results are kept only past the warm-up; the waste is the
        # warm-up's share of training (1 % at the paper's protocol).
        with jax.named_scope("agent_update"):
            new_agent, info = agent.update(agent_state, batch, weights)
            return jax.tree.map(lambda n, o: jnp.where(do, n, o), new_agent, agent_state), info

    def after_update(replay, sample_info, info, do):
        with jax.named_scope("replay_after_update"):
            return mech.after_update(replay, sample_info, info, do)

    def step_info(losses, do, guard):
        """One step's info from its updates' losses (leading axis: the step's updates; None without updates)."""
        if config.updates_per_step == 0:
            z = jnp.zeros(())
            return {**{k: z for k in LOSSES}, "updated": z, **guard}
        info = jax.tree.map(lambda x: jnp.where(do, jnp.mean(x), 0.0), losses)
        return {**info, "updated": do.astype(jnp.float32), **guard}

    def update(ts: TrainState, guard, key, keep: str = "select"):
        """The step's gradient updates from the replay as it stands (after :func:`store`); ``keep``:
        one of :data:`KEEP` ("always"/"never" only where the caller knows the flag's value)."""
        if keep not in KEEP:
            raise ValueError(f"keep must be one of {KEEP}, got {keep!r}")
        ts, do = begin_update(ts)
        if keep != "select":
            do = jnp.asarray(keep == "always")
        if config.updates_per_step == 0:
            return ts, step_info(None, do, guard)

        def one(carry, k):
            agent_state, r = carry
            # The draw runs whatever ``keep`` says: it advances the mechanism's state (PER's
            # sample count, which anneals beta) during the warm-up too.
            r, batch, weights, sample_info = draw(r, k)
            if keep == "never":  # the update's info as zeros: what the flag masks it to
                _, shapes = jax.eval_shape(agent.update, agent_state, batch, weights)
                info = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)
            elif keep == "always":
                with jax.named_scope("agent_update"):
                    agent_state, info = agent.update(agent_state, batch, weights)
            else:
                agent_state, info = agent_update(agent_state, batch, weights, do)
            return (agent_state, after_update(r, sample_info, info, do)), {k2: info[k2] for k2 in LOSSES}

        (agent_state, rep), losses = jax.lax.scan(one, (ts.agent, ts.replay), jax.random.split(key, config.updates_per_step))
        return ts.replace(agent=agent_state, replay=rep), step_info(losses, do, guard)

    def learn(ts: TrainState, transitions: Transition, key, keep: str = "select"):
        # One program: the add writes the buffer in place, one seed included (ring_buffer.add's
        # note; tests/test_train.py checks the compiled program for copies).
        ts, guard = store(ts, transitions)
        return update(ts, guard, key, keep)

    def end_episode(ts: TrainState, final_metrics, infos):
        n_up = jnp.sum(infos["updated"])
        mean_up = lambda x: jnp.sum(x * infos["updated"]) / jnp.maximum(n_up, 1.0)  # noqa: E731
        actor_loss = mean_up(infos["actor_loss"])
        critic_loss = mean_up(infos["critic_loss"])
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

    # What two learners must agree on for one vmapped act and update to serve both (lockstep.py).
    share = repr((config.agent.algo, config_io.to_dict(config.agent), obs_size, config.batch_size, config.updates_per_step,
                  config.warmup_steps, n_envs, tuple(cfg_env.action_low), tuple(cfg_env.action_high)))  # fmt: skip
    parts = StepParts(share, config.updates_per_step, act_agent, begin_update, draw, agent_update, after_update, step_info)
    return Learner(init, episode_keys, act, learn, end_episode, store=store, update=update, parts=parts,
                   replay_size=replay_size,
                   gail_round_parts=None if pipeline is None else pipeline.round)  # fmt: skip


def gail_parts(ts: TrainState):
    """What a GAIL round reads and writes: (the GAIL state, M_e)."""
    return ts.gail, ts.replay.pools[0]


def with_gail_parts(ts: TrainState, parts) -> TrainState:
    g, expert_pool = parts
    return ts.replace(gail=g, replay=ts.replay.replace(pools=(expert_pool, *ts.replay.pools[1:])))


def gail_round(learner: Learner, ts: TrainState) -> TrainState:
    """NETM: one GAIL round on the whole training state."""
    return with_gail_parts(ts, learner.gail_round_parts(*gail_parts(ts)))


def _all_finite(tree):
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating)]
    return jnp.all(jnp.stack(leaves))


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
    backend with ``cpu_loop="jit"``) rather than the cpu backend's host loop (``train_loops.run_host``)."""
    return config.env.backend == "mjx" or config.cpu_loop == "jit"


def make_env(config: TrainConfig):
    """The run's environment: for the cpu backend's jitted loop the jittable one (envs/callback_env.py)."""
    if config.env.backend == "cpu" and config.cpu_loop == "jit":
        from netm_jax.envs.callback_env import PandaCallbackEnv

        return PandaCallbackEnv(config.env)
    return envs.from_config(config.env)


def gail_every(config: TrainConfig, pipeline: Optional[gail_pipeline.Pipeline]) -> int:
    """Learner episodes between GAIL rounds during training (0: none)."""
    return config.gail.every if pipeline is not None else 0


def gail_rounds(learner: Learner):
    """``rounds(parts, n) -> (parts, generator success of each round (n,))``: n of NETM's GAIL
    rounds on ``parts = gail_parts(ts)``. The runner jits it once (``runner.jit_gail_rounds``)
    and calls it with n = 1 for the pre-fill and between blocks of learner episodes, so the round
    compiles once a run; taking the parts alone, not the whole state, its program is the same for
    every learner of one pipeline, and JAX's persistent compilation cache compiles it once."""

    def rounds(parts, n: int):
        def one(parts, _):
            parts = learner.gail_round_parts(*parts)
            return parts, parts[0].stats["generator_success"]

        return jax.lax.scan(one, parts, None, length=n)

    return rounds


def _episode_fn(config: TrainConfig, env, learner: Learner, keep: str = "select"):
    """One learner episode (the scan body of the chunks): reset, 100 steps of act / step / learn, end.
    ``keep``: ``learn``'s (:data:`KEEP`), for every step of the episode."""
    reset_kwargs = reset_kwargs_of(config)

    def episode(ts: TrainState, _):
        ts, reset_keys, step_keys = learner.episode_keys(ts)
        env_state = jax.vmap(lambda k: env.reset(k, **reset_kwargs(ts.seed_index)))(reset_keys)

        def step(carry, key):
            ts, es = carry
            k_act, k_learn = jax.random.split(key)
            with jax.named_scope("agent_act"):  # labels for benchmarks/kernel_census.py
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
        raise ValueError("make_chunk runs the mjx backend, or the cpu backend with cpu_loop='jit'; the cpu backend's host loop is netm_jax.runner's")
    env = make_env(config) if env is None else env
    pipeline = make_pipeline(config) if pipeline == "auto" else pipeline
    learner = make_learner(config, env.observation_size, pipeline) if learner is None else learner
    return pipeline, learner, _episode_fn(config, env, learner, keep)


def make_episodes(config: TrainConfig, env=None, pipeline="auto", learner: Optional[Learner] = None, keep: str = "select"):
    """(init(key) -> TrainState, run(TrainState, n_episodes static) -> (TrainState, metrics (n,))):
    learner episodes alone, no GAIL round (the runner interleaves NETM's rounds as calls of their
    own: one program each compiles faster than the two in one, and the round's program is the
    pre-fill's). ``learner``: reuse one (the runner's, whose GAIL round is already compiled).
    ``keep``: ``learn``'s for every step (:data:`KEEP`; "always"/"never" where the caller knows
    every step of the call is past the warm-up, or in it: ``train_loops.KeepSchedule.chunk``)."""
    _, learner, episode = _parts(config, env, pipeline, learner, keep)

    def run(ts: TrainState, n_episodes: int):
        return jax.lax.scan(episode, ts, None, length=n_episodes)

    return learner.init, run


def make_chunk(config: TrainConfig, env=None, pipeline="auto", learner: Optional[Learner] = None):
    """(init(key) -> TrainState, run(TrainState, n_episodes static) -> (TrainState, metrics (n,))).

    With NETM's pipeline a GAIL round follows every ``gail.every``-th episode of the chunk, so
    chunks whose length is a multiple of it keep the schedule exact across chunks (the runner's
    are). The whole schedule in one program, as :func:`make_train` needs; the runner runs the same
    schedule as separate calls (:func:`make_episodes`, :func:`gail_rounds`)."""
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
