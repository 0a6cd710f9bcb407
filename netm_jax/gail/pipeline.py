"""The expert pipeline of NETM: a GAIL generator and discriminator, the experience filter, and the
self-increasing expert pool M_e (the paper's section 3.1.1 and its Figure 2).

    pipe = pipeline.for_run(train_config)                 # or pipeline.make(cfg.gail, cfg.agent, env, demos)
    gs = pipe.init(key)                                   # BC warm start of the generator on the demos
    gs = jax.jit(pipe.init)(key, 0, pipe.demos)           # the same, the demos an argument, not constants
    gs, expert_pool = pipe.round(gs, expert_pool)         # one GAIL round (below)
    gs = pipe.add_learner_successes(gs, cache, success)   # the learner's successes become positives

One round, all of it pure JAX (jit/vmap/scan):

1. the generator (:mod:`netm_jax.gail.generator`) plays ``generator_episodes`` episodes in ``num_envs``
   MJX environments at once, learning on the discriminator's reward as it goes;
2. the experience filter: every generated episode is judged by the environment's one success
   definition; the successful ones, with the environment's own rewards, are appended to M_e
   (FIFO: once full the oldest transitions go first);
3. the discriminator is scored on held-out data (demonstrations it never trains on, and the
   generator's fresh episode before it trains on it), then takes ``disc_steps`` Adam steps:
   positives from the demonstrations plus the learner's successful transitions, negatives from
   the generator's buffer. Generator and discriminator alternate, each fixed while the other
   trains.

M_e is fed only by the filter on the generator's episodes (the paper's Figure 2). The learner's
successful episodes reach M_e through GAIL: they join the discriminator's positives and so pull
the generator towards them; ``positives_learner_share`` logs how much of the positives they are.
The demonstrations are ``init``'s argument and then live in the GAIL state (padded:
:func:`netm_jax.gail.demos.group_demos`), so the warm start's and the round's programs are the same
whatever the expert's successes.
"""

from __future__ import annotations

import sys
from typing import Any, NamedTuple, Optional

import jax
import jax.numpy as jnp
import optax
from flax import struct

from netm_jax import agents, envs
from netm_jax.agents.base import Transition
from netm_jax.agents.config import AgentConfig
from netm_jax.gail import discriminator, generator
from netm_jax.gail import demos as demos_lib
from netm_jax.gail.config import GailConfig
from netm_jax.replay import ring_buffer
from netm_jax.validation import ConfigError

STATS = ("generator_success", "disc_acc_expert", "disc_acc_generator", "disc_loss", "expert_pool_admitted")


@struct.dataclass
class Positive:
    obs: jax.Array
    action: jax.Array
    from_learner: jax.Array  # 1.0 for the learner's successful transitions, 0.0 for demonstrations


@struct.dataclass
class GailState:
    disc: discriminator.DiscState
    generator: Any  # the generator's agent state (DDPG or SAC)
    anchor_opt: Any  # the Adam state of the generator's behaviour-cloning anchor (its own, see GailConfig)
    gen_buffer: ring_buffer.RingBuffer  # the generator's transitions (environment reward kept; D's used)
    positives: ring_buffer.RingBuffer  # of Positive
    key: jax.Array
    rounds: jax.Array  # int32
    admitted_total: jax.Array  # int32 transitions the filter has put into M_e
    stats: dict  # the latest round's figures (STATS), plus bc_loss from the warm start
    group: jax.Array  # int32: which group's scenario (a scenario sweep's; 0 otherwise)
    demos: Any  # this agent's group's demonstrations: a GroupDemos without the group axis


class Pipeline(NamedTuple):
    init: Any  # (key, group=0, demos=None) -> GailState; demos: a GroupDemos (None: the pipeline's own, as constants)
    round: Any  # (GailState, expert pool RingBuffer) -> (GailState, expert pool)
    add_learner_successes: Any  # (GailState, episode cache data (E, T, ...), success (E,)) -> GailState
    stats: Any  # GailState -> dict of scalars
    demos: Any = None  # the GroupDemos it was made with (init's argument, for a program that must not hold them)


def _init_state(cfg: GailConfig, agent, agent_cfg: AgentConfig, env_cfg, key, group, demos) -> GailState:
    """An agent's GAIL state: the behaviour-cloned generator, a fresh D, the demonstrations as D's first positives."""
    k_disc, k_gen, k_bc, k_loop = jax.random.split(key, 4)
    gen, bc_loss = generator.warm_start(cfg, agent, agent_cfg, k_gen, k_bc, demos, env_cfg)
    obs_size, act_size = env_cfg.observation_size, env_cfg.action_size
    obs = jnp.zeros(obs_size)
    example = Transition(obs, jnp.zeros(act_size), jnp.zeros(()), obs, jnp.zeros(()))
    positives = ring_buffer.init(cfg.positive_capacity, Positive(obs, jnp.zeros(act_size), jnp.zeros(())))
    real = jnp.arange(demos.train_obs.shape[0]) < demos.train_n  # the group's own, not the padding
    positives = ring_buffer.add_masked(
        positives, Positive(demos.train_obs, demos.train_act, jnp.zeros(real.shape)), real
    )
    stats = {k: jnp.zeros(()) for k in STATS}
    stats["bc_loss"] = bc_loss
    return GailState(
        disc=discriminator.init(k_disc, obs_size, act_size, cfg.disc_config()),
        generator=gen,
        anchor_opt=optax.adam(cfg.generator_bc_lr).init(gen.actor_params),
        gen_buffer=ring_buffer.init(cfg.generator_capacity, example),
        positives=positives,
        key=k_loop,
        rounds=jnp.zeros((), jnp.int32),
        admitted_total=jnp.zeros((), jnp.int32),
        stats=stats,
        group=group,
        demos=demos,
    )


def _judge_and_train_disc(cfg: GailConfig, gs: GailState, key, fresh):
    """D's accuracy on the group's held-out demonstrations and on the generator's ``fresh`` (obs, action)
    pairs, before it trains on them; then ``disc_steps`` Adam steps. Returns (D, expert accuracy,
    generator accuracy, the last step's loss or None without steps)."""
    real = jnp.arange(gs.demos.out_obs.shape[0]) < gs.demos.out_n  # the group's own, not the padding
    expert_right = discriminator.logit(gs.disc, gs.disc.params, gs.demos.out_obs, gs.demos.out_act) > 0
    acc_expert = jnp.sum(jnp.where(real, expert_right, False).astype(jnp.float32)) / jnp.maximum(jnp.sum(real), 1)
    acc_gen = jnp.mean((discriminator.logit(gs.disc, gs.disc.params, *fresh) < 0).astype(jnp.float32))

    def disc_step(d, k):
        kp, kn, kg = jax.random.split(k, 3)
        pos, _ = ring_buffer.sample(gs.positives, kp, cfg.batch_size)
        neg, _ = ring_buffer.sample(gs.gen_buffer, kn, cfg.batch_size)
        d, info = discriminator.update(d, (pos.obs, pos.action), (neg.obs, neg.action), kg)
        return d, info["disc_loss"]

    disc, losses = jax.lax.scan(disc_step, gs.disc, jax.random.split(key, cfg.disc_steps))
    return disc, acc_expert, acc_gen, (losses[-1] if cfg.disc_steps else None)


def make(cfg: GailConfig, agent_cfg: AgentConfig, env, demos, batch_size: int = 64, dynamic=None) -> Pipeline:
    """``env``: the MJX env the generator plays in (its config decides the task); ``demos``: a
    :class:`netm_jax.gail.demos.Demos`; ``batch_size``: the generator's update batch (the learner's).

    A scenario sweep (groups of agents in different scenarios, one program): ``demos`` one Demos
    per group and ``dynamic`` each group's scenario flag; an agent's pipeline, made by
    ``init(key, group)``, clones, anchors to and judges against its group's demonstrations only,
    and its generator plays its group's scenario."""
    agent_cfg = generator.agent_config(cfg, agent_cfg)
    agent = agents.get(agent_cfg.algo)
    obs_size, act_size = env.cfg.observation_size, env.cfg.action_size
    per_group = tuple(demos) if dynamic is not None else (demos,)
    if dynamic is not None and len(per_group) != len(dynamic):
        raise ValueError(f"{len(per_group)} demos for {len(dynamic)} groups: one each")
    gd = demos_lib.group_demos(per_group, cfg.held_out)
    episode = generator.make_episode(
        cfg, agent, env, batch_size, None if dynamic is None else jnp.asarray(dynamic, bool)
    )

    def init(key, group=0, demos=None) -> GailState:
        g_idx = jnp.asarray(group, jnp.int32)
        d = jax.tree.map(lambda x: x[g_idx], gd if demos is None else demos)  # the group's own
        return _init_state(cfg, agent, agent_cfg, env.cfg, key, g_idx, d)

    def round_(gs: GailState, expert_pool: ring_buffer.RingBuffer):
        key, k_eps, k_disc = jax.random.split(gs.key, 3)
        succ, admitted = [], 0
        for k in jax.random.split(k_eps, cfg.generator_episodes):  # static, small
            gs, trs, success = episode(gs, k)
            expert_pool, n = admit(expert_pool, trs, success)
            admitted = admitted + n
            succ.append(jnp.mean(success.astype(jnp.float32)))
        fresh = (trs.obs.reshape(-1, obs_size), trs.action.reshape(-1, act_size))  # the last episode, unseen by D
        disc, acc_expert, acc_gen, loss = _judge_and_train_disc(cfg, gs, k_disc, fresh)
        stats = dict(gs.stats)
        stats.update(
            generator_success=jnp.mean(jnp.stack(succ)),
            disc_acc_expert=acc_expert,
            disc_acc_generator=acc_gen,
            disc_loss=gs.stats["disc_loss"] if loss is None else loss,
            expert_pool_admitted=jnp.asarray(admitted, jnp.float32),
        )
        gs = gs.replace(
            disc=disc, key=key, rounds=gs.rounds + 1, admitted_total=gs.admitted_total + admitted, stats=stats
        )
        return gs, expert_pool

    return Pipeline(init, round_, add_learner_successes, stats, gd)


def add_learner_successes(gs: GailState, cache_data: Transition, success):
    """The learner's successful episodes (episode cache, (E, T, ...)) join D's positives."""
    items = Positive(cache_data.obs, cache_data.action, jnp.ones(cache_data.reward.shape))
    return gs.replace(positives=add_episodes(gs.positives, items, success)[0])


def stats(gs: GailState) -> dict:
    """The latest round's figures, the positives' size and the learner's share of them, and M_e's admissions."""
    pos = gs.positives
    held = jnp.arange(pos.capacity) < pos.size
    share = jnp.sum(jnp.where(held, pos.data.from_learner, 0.0)) / jnp.maximum(pos.size, 1)
    out = {f"gail_{k}": v for k, v in gs.stats.items()}
    out.update(
        gail_rounds=gs.rounds,
        gail_positives=pos.size,
        gail_positives_learner_share=share,
        gail_expert_pool_admitted_total=gs.admitted_total,
    )
    return out


def add_episodes(buf: ring_buffer.RingBuffer, episodes, success):
    """Append the successful episodes of ``episodes`` (leaves (E, T, ...)) to ``buf``, in order,
    oldest evicted first once full. Returns (buffer, items added)."""
    n_envs, length = success.shape[0], jax.tree.leaves(episodes)[0].shape[1]
    flat = jax.tree.map(lambda x: x.reshape((n_envs * length,) + x.shape[2:]), episodes)
    mask = jnp.repeat(jnp.asarray(success, bool), length)
    return ring_buffer.add_masked(buf, flat, mask), jnp.sum(mask).astype(jnp.int32)


def admit(expert_pool: ring_buffer.RingBuffer, trs: Transition, success):
    """The experience filter: the successful generated episodes ``trs`` ((E, T, ...)) into M_e."""
    return add_episodes(expert_pool, trs, success)


def _run_demos(config, expert_envs, scenarios, placeholder_demos: bool) -> dict:
    """{scenario: Demos}: the expert's rolled at start-up, a demos file's, or zeros of their shape."""
    g = config.gail
    if placeholder_demos and not g.demos:  # a file is read as it is: its shapes are its own
        return {
            sc: demos_lib.placeholder(e.cfg, e.observation_size, tried=g.demo_episodes) for sc, e in expert_envs.items()
        }
    if g.demos:
        return {sc: demos_lib.load(g.demos, e.cfg) for sc, e in expert_envs.items()}
    first = expert_envs[scenarios[0]]  # its reset takes each scenario's flag: one rollout program for all
    return demos_lib.generate_scenarios(first.cfg, list(expert_envs), g.demo_episodes, config.seed, first)


def for_run(config, placeholder_demos: bool = False) -> Optional[Pipeline]:
    """NETM's pipeline for a run's ``TrainConfig`` (generator in the MJX env, whatever the learner's
    backend), or None for the other mechanisms, or when the demonstrations fail and ``gail.fallback``
    is "ntm". ``placeholder_demos``: zeros of the demonstrations' shape instead of the expert's (or
    the file's) episodes, for a program that is only compiled (``netm_jax.precompile``)."""
    if config.replay.name != "netm":
        return None
    # A scenario sweep gets each scenario's demonstrations, and its generators play their group's scenario.
    scenarios = config.scenario_sweep or (config.env.scenario,)
    expert_envs = {
        sc: envs.from_config(config.env.replace(backend="mjx", scenario=sc)) for sc in dict.fromkeys(scenarios)
    }
    try:
        per_scenario = _run_demos(config, expert_envs, scenarios, placeholder_demos)
    except ConfigError as err:
        if config.gail.fallback != "ntm":
            raise
        print(f"netm: {err}; gail.fallback='ntm': training without GAIL, M_e stays empty (NTM)", file=sys.stderr)
        return None
    groups = [label["scenario"] for label in config.group_labels()]  # one group, the env's scenario, without a sweep
    demos = [per_scenario[sc] for sc in groups]
    sweep = bool(config.scenario_sweep)
    return make(
        config.gail,
        config.agent,
        expert_envs[config.env.scenario],
        demos if sweep else demos[0],
        config.batch_size,
        dynamic=[sc == "dynamic" for sc in groups] if sweep else None,
    )
