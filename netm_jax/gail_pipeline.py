"""The expert pipeline of NETM: a GAIL generator and discriminator, the experience filter, and the
self-increasing expert pool M_e (the paper's section 3.1.1 and its Figure 2).

    pipe = gail_pipeline.make(config.gail, train_config, env, demos)
    gs = pipe.init(key)                                   # BC warm start of the generator on the demos
    gs = jax.jit(pipe.init)(key, 0, pipe.demos)           # the same, the demos an argument, not constants
    gs, expert_pool = pipe.round(gs, expert_pool)         # one GAIL round (below)
    gs = pipe.add_learner_successes(gs, cache, success)   # the learner's successes become positives

One round, all of it pure JAX (jit/vmap/scan):

1. the generator (a SAC agent by default, ``generator_algo``; whatever the learner's algorithm) plays ``generator_episodes``
   episodes in ``num_envs`` MJX environments at once. Every step its transitions enter its own
   replay buffer and it takes ``generator_updates_per_step`` updates on batches whose reward is
   the discriminator's, r = -log(1 - D(s, a)), computed at sampling time from the current D
   (off-policy GAIL, as in Discriminator-Actor-Critic);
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

The demonstrations are data, not part of any program: padded to the most the expert's rollout (or
the demos file) could give (:func:`padded_episodes`), they are ``init``'s argument and then live
in the GAIL state, so the warm start's and the round's programs are the same whatever the
expert's successes and can be compiled before they are known (``netm_jax.precompile``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple, Tuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from netm_jax import agents, gail, validation
from netm_jax.agents.base import Transition, adam_step
from netm_jax.agents.config import AgentConfig
from netm_jax.replay import ring_buffer

FALLBACKS = ("error", "ntm")
# The agent-state fields the actor delay holds fixed (those an agent has).
ACTOR_FIELDS = ("actor_params", "actor_opt", "target_actor_params", "log_alpha", "alpha_opt")


@dataclasses.dataclass(frozen=True)
class GailConfig:
    demos: str = ""  # .npz from `netm-jax demos`; "" = roll the scripted expert at start-up
    # Expert episodes rolled when no demos file is given (the successful ones are kept). Measured:
    # 20 episodes (8 successes, static) clone into a policy that succeeds in 0-5 % of episodes; 200
    # (121) into one that succeeds in 85 % (experiments/generator_warm_start.py, CPU).
    demo_episodes: int = 200
    held_out: float = 0.2  # share of the demo episodes kept out of the discriminator's training (>= 1 episode)
    num_envs: int = 16  # the generator's parallel environments
    # The generator's algorithm, whatever the learner's. SAC by default: a DDPG generator explores
    # with the learner's Gaussian noise (0.2 of the action box, about 4x the spread SAC's clone
    # learns), and on the GPU (Table 2, DDPG-NETM, static, 3 seeds) it succeeded in 0-6 % of its
    # episodes even while its cloned actor was held, 0.17 % over 300 rounds, so M_e never filled;
    # the SAC generator filled it in 35 rounds (26 %, NETM-SAC, dynamic).
    generator_algo: str = "sac"
    generator_episodes: int = 1  # G: generator episodes per round
    generator_updates_per_step: int = 1
    # The generator's actor (and SAC's temperature) stays at its behaviour-cloned values for this
    # many updates while its critic learns D's reward: a random critic's gradient would otherwise
    # undo the warm start (experiments/generator_warm_start.py: released at the learner's
    # step size, success falls from 25-38 % to 0 % in the first round after the release).
    generator_actor_delay: int = 2000
    # The generator's actor step size once released: the learner's. What keeps it from collapsing
    # is the anchor and the temperature below (experiments/generator_warm_start.py, "anchor", dynamic,
    # 16 envs, CPU: without them success fell from 19-25 % to 0 % in the first round after the release,
    # at this rate and at 1e-5; at 1e-6 the collapse was only slower).
    generator_actor_lr: float = 1.5e-4
    # Once the actor is released, every generator update is followed by one behaviour-cloning step
    # on a batch of demonstrations at this step size (0 = off), on an Adam state of its own (sharing
    # the actor's would mix the two gradients in one moment estimate): an anchor to the
    # demonstrations, the alternating form of TD3+BC's actor loss (RL term + lambda * BC term), so
    # that a critic fitted to D's still-moving reward cannot walk the generator away from the reach
    # it cloned. Measured (same study, 17 rounds after the release): anchor 1e-3, success 33 % (44 %
    # over the last 10 rounds; the cloned policy, held: 19 %); 1e-4, 0 %; off, 0 %.
    generator_bc_lr: float = 1e-3
    # SAC generator: its starting temperature. At the learner's 1.0 the entropy bonus (alpha *
    # -log pi, about 5 a step for the cloned policy) outweighs D's reward (0 to 5) and the actor
    # widens its spread first: measured on CPU, log sigma rose from -3.1 to -2.8 in 400 updates
    # even at actor lr 1e-6. (DDPG ignores it.)
    generator_init_alpha: float = 0.01
    disc_steps: int = 10  # D: discriminator steps per round
    batch_size: int = 256  # positives and negatives per discriminator step (each)
    every: int = 10  # K: learner episodes between rounds during training (0 = only the pre-fill)
    prefill: int = 10_000  # transitions in M_e before the learner starts (the paper: 10,000)
    prefill_max_rounds: int = 300  # the pre-fill's budget; then `fallback` decides
    fallback: str = "error"  # pre-fill short of its target: "error" stops, "ntm" warns and trains on what there is
    bc_steps: int = 2000  # behaviour-cloning steps of the generator's actor on the demos before GAIL (0 = none)
    bc_batch_size: int = 256
    bc_lr: float = 1e-3
    disc_hidden: Tuple[int, ...] = (256, 256)
    disc_lr: float = 3e-4
    grad_penalty: float = 0.0  # optional WGAN-GP-style penalty on D (0 = off, as in the paper)
    generator_capacity: int = 100_000
    positive_capacity: int = 50_000

    def __post_init__(self):
        validation.number("gail.demo_episodes", self.demo_episodes, 1, 100_000, integer=True)
        validation.number("gail.held_out", self.held_out, 0.0, 1.0, hi_open=True)
        validation.number("gail.num_envs", self.num_envs, 1, 1 << 16, integer=True)
        validation.choice("gail.generator_algo", self.generator_algo, agents.ALGOS)
        validation.number("gail.generator_episodes", self.generator_episodes, 1, 1000, integer=True)
        validation.number("gail.generator_updates_per_step", self.generator_updates_per_step, 0, 64, integer=True)
        validation.number("gail.generator_actor_delay", self.generator_actor_delay, 0, None, integer=True)
        validation.number("gail.generator_actor_lr", self.generator_actor_lr, 0.0, None, lo_open=True)
        validation.number("gail.generator_bc_lr", self.generator_bc_lr, 0.0, None)
        validation.number("gail.generator_init_alpha", self.generator_init_alpha, 0.0, None, lo_open=True)
        validation.number("gail.disc_steps", self.disc_steps, 0, 100_000, integer=True)
        validation.number("gail.batch_size", self.batch_size, 1, 1 << 16, integer=True)
        validation.number("gail.every", self.every, 0, None, integer=True)
        validation.number("gail.prefill", self.prefill, 0, None, integer=True)
        validation.number("gail.prefill_max_rounds", self.prefill_max_rounds, 1, None, integer=True)
        validation.choice("gail.fallback", self.fallback, FALLBACKS)
        validation.number("gail.bc_steps", self.bc_steps, 0, None, integer=True)
        validation.number("gail.bc_batch_size", self.bc_batch_size, 1, 1 << 16, integer=True)
        validation.number("gail.bc_lr", self.bc_lr, 0.0, None, lo_open=True)
        validation.number("gail.generator_capacity", self.generator_capacity, 1, None, integer=True)
        validation.number("gail.positive_capacity", self.positive_capacity, 1, None, integer=True)
        self.disc_config()  # validates the discriminator's fields

    def disc_config(self) -> gail.DiscConfig:
        return gail.DiscConfig(tuple(self.disc_hidden), self.disc_lr, self.grad_penalty)

    def n_transitions(self, episode_length: int = 100) -> int:
        """Transitions of memory the pipeline allocates (for the up-front memory check): its buffers,
        its generator's episode, and its padded demonstrations (at most ``demo_episodes`` episodes;
        a demos file of more is not counted)."""
        return self.generator_capacity + self.positive_capacity + (self.num_envs + self.demo_episodes) * episode_length


STATS = ("generator_success", "disc_acc_expert", "disc_acc_generator", "disc_loss", "expert_pool_admitted")


@struct.dataclass
class Positive:
    obs: jax.Array
    action: jax.Array
    from_learner: jax.Array  # 1.0 for the learner's successful transitions, 0.0 for demonstrations


@struct.dataclass
class GailState:
    disc: gail.DiscState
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


def _split(n: int, held_out: float):
    """(training, held-out) episodes of ``n`` demonstrations; at least one held out when there are two or more."""
    n_out = 0 if n < 2 else max(1, int(round(held_out * n))) if held_out > 0 else 0
    n_out = min(n_out, n - 1)
    return n - n_out, n_out


def split_demos(demos, held_out: float):
    """(training, held-out) demo episodes; at least one held out when there are two or more."""
    return _split(demos.episodes, held_out)


def padded_episodes(capacity: int, held_out: float):
    """(training, held-out) episodes the padded arrays hold for up to ``capacity`` demonstrations:
    the most :func:`split_demos` gives any count from 1 to ``capacity`` (without a held-out
    episode the held-out arrays are the training ones)."""
    sizes = [_split(n, held_out) for n in range(1, capacity + 1)]
    return max(t for t, _ in sizes), max(o or t for t, o in sizes)


def demo_capacity(demos) -> int:
    """The most episodes ``demos`` could have held: the expert's rollout keeps its successes of
    ``episodes_tried`` episodes; a file's count is its own."""
    return max(demos.episodes, demos.episodes_tried)


@struct.dataclass
class GroupDemos:
    """Each group's training and held-out demonstrations, flattened to transitions and padded
    (leading axis: group; :func:`padded_episodes` of the largest :func:`demo_capacity`, so the
    shapes do not depend on how many of the expert's episodes succeeded); ``*_n``: each group's
    real count. Indexed by a group (``jax.tree.map(lambda x: x[g], gd)``), one agent's, as the
    GAIL state holds it."""

    train_obs: jax.Array  # (G, N, O)
    train_act: jax.Array  # (G, N, A)
    train_n: jax.Array  # (G,) int32
    out_obs: jax.Array
    out_act: jax.Array
    out_n: jax.Array


def group_demos(demos_per_group, held_out: float) -> GroupDemos:
    """Split each group's :class:`netm_jax.demos.Demos` (:func:`split_demos`) and stack them.
    Without a held-out episode the expert accuracy is measured on the training demos (the docs say so)."""
    length = demos_per_group[0].obs.shape[1]
    cap_train, cap_out = (length * e for e in padded_episodes(max(demo_capacity(d) for d in demos_per_group), held_out))
    parts = []
    for d in demos_per_group:
        n_train, n_out = split_demos(d, held_out)
        flat = lambda x: np.asarray(x, np.float32).reshape((-1,) + x.shape[2:])  # noqa: E731  (episodes, T, ...) -> (episodes * T, ...)
        tr = (flat(d.obs[:n_train]), flat(d.action[:n_train]))
        parts.append((tr, (flat(d.obs[n_train:]), flat(d.action[n_train:])) if n_out else tr))

    def stack(arrays, n):
        return jnp.asarray(np.stack([np.pad(a, [(0, n - a.shape[0])] + [(0, 0)] * (a.ndim - 1)) for a in arrays]))

    count = lambda xs: jnp.asarray([x.shape[0] for x in xs], jnp.int32)  # noqa: E731
    return GroupDemos(stack([p[0][0] for p in parts], cap_train), stack([p[0][1] for p in parts], cap_train), count([p[0][0] for p in parts]),
                      stack([p[1][0] for p in parts], cap_out), stack([p[1][1] for p in parts], cap_out), count([p[1][0] for p in parts]))  # fmt: skip


def make(cfg: GailConfig, agent_cfg: AgentConfig, env, demos, batch_size: int = 64, dynamic=None) -> Pipeline:
    """``env``: the MJX env the generator plays in (its config decides the task); ``demos``: a
    :class:`netm_jax.demos.Demos`; ``batch_size``: the generator's update batch (the learner's).

    A scenario sweep (groups of agents in different scenarios, one program): ``demos`` one Demos
    per group and ``dynamic`` each group's scenario flag; an agent's pipeline, made by
    ``init(key, group)``, clones, anchors to and judges against its group's demonstrations only,
    and its generator plays its group's scenario."""
    # The generator's own agent: its algorithm, actor step size and temperature; the networks are the learner's.
    agent_cfg = dataclasses.replace(agent_cfg, algo=cfg.generator_algo, actor_lr=cfg.generator_actor_lr, init_alpha=cfg.generator_init_alpha)
    agent = agents.get(agent_cfg.algo)
    env_cfg = env.cfg
    length, obs_size, act_size = env_cfg.episode_length, env_cfg.observation_size, env_cfg.action_size
    low, high = jnp.asarray(env_cfg.action_low), jnp.asarray(env_cfg.action_high)
    per_group = tuple(demos) if dynamic is not None else (demos,)
    if dynamic is not None and len(per_group) != len(dynamic):
        raise ValueError(f"{len(per_group)} demos for {len(dynamic)} groups: one each")
    gd = group_demos(per_group, cfg.held_out)
    flags = None if dynamic is None else jnp.asarray(dynamic, bool)
    disc_cfg = cfg.disc_config()

    def demo_batch(d: GroupDemos, k, n):
        """n random training transitions of one agent's demonstrations ``d``."""
        idx = jax.random.randint(k, (n,), 0, d.train_n)
        return d.train_obs[idx], d.train_act[idx]

    def init(key, group=0, demos=None) -> GailState:
        k_disc, k_gen, k_bc, k_loop = jax.random.split(key, 4)
        g_idx = jnp.asarray(group, jnp.int32)
        d = jax.tree.map(lambda x: x[g_idx], gd if demos is None else demos)  # the group's own
        generator = agent.init(k_gen, obs_size, act_size, agent_cfg, low, high)

        def bc(g, k):
            return agent.behaviour_clone(g, *demo_batch(d, k, cfg.bc_batch_size), cfg.bc_lr)

        generator, bc_losses = jax.lax.scan(bc, generator, jax.random.split(k_bc, cfg.bc_steps))
        obs = jnp.zeros(obs_size)
        example = Transition(obs, jnp.zeros(act_size), jnp.zeros(()), obs, jnp.zeros(()))
        positives = ring_buffer.init(cfg.positive_capacity, Positive(obs, jnp.zeros(act_size), jnp.zeros(())))
        real = jnp.arange(d.train_obs.shape[0]) < d.train_n  # the group's own, not the padding
        positives = ring_buffer.add_masked(positives, Positive(d.train_obs, d.train_act, jnp.zeros(real.shape)), real)
        z = jnp.zeros(())
        stats = {k: z for k in STATS}
        stats["bc_loss"] = bc_losses[-1] if cfg.bc_steps else z
        return GailState(
            disc=gail.init(k_disc, obs_size, act_size, disc_cfg),
            generator=generator,
            anchor_opt=optax.adam(cfg.generator_bc_lr).init(generator.actor_params),
            gen_buffer=ring_buffer.init(cfg.generator_capacity, example),
            positives=positives,
            key=k_loop,
            rounds=jnp.zeros((), jnp.int32),
            admitted_total=jnp.zeros((), jnp.int32),
            stats=stats,
            group=g_idx,
            demos=d,
        )

    def generator_episode(gs: GailState, key):
        """One episode of the generator in ``num_envs`` envs, learning on D's reward as it goes."""
        k_reset, k_steps = jax.random.split(key)
        reset = env.reset if flags is None else (lambda k: env.reset(k, flags[gs.group]))  # noqa: E731
        env_state = jax.vmap(reset)(jax.random.split(k_reset, cfg.num_envs))

        def step(carry, k):
            gs, es = carry
            k_act, k_up = jax.random.split(k)
            action = agent.act(gs.generator, es.obs, k_act, True)
            nxt = jax.vmap(env.step)(es, action)
            tr = Transition(es.obs, action, nxt.reward, nxt.obs, jnp.zeros_like(nxt.reward))
            buf = ring_buffer.add(gs.gen_buffer, tr)

            def update(carry, ku):
                g, anchor_opt = carry
                k_batch, k_demo = jax.random.split(ku)
                batch, _ = ring_buffer.sample(buf, k_batch, batch_size)
                batch = batch.replace(reward=gail.reward(gs.disc, batch.obs, batch.action))
                new = agent.update(g, batch)[0]
                new_opt = anchor_opt
                if cfg.generator_bc_lr > 0:
                    d_obs, d_act = demo_batch(gs.demos, k_demo, cfg.bc_batch_size)
                    bc = lambda p: agent.bc_loss(new, p, d_obs, d_act)  # noqa: E731, B023
                    params, new_opt, _ = adam_step(new.actor_params, anchor_opt, bc, cfg.generator_bc_lr)
                    new = new.replace(actor_params=params)
                hold = new.steps <= cfg.generator_actor_delay
                keep = lambda o, n: jax.tree.map(lambda a, b: jnp.where(hold, a, b), o, n)  # noqa: E731
                held = {f: keep(getattr(g, f), getattr(new, f)) for f in ACTOR_FIELDS if hasattr(g, f)}
                return (new.replace(**held), keep(anchor_opt, new_opt)), None

            carry = (gs.generator, gs.anchor_opt)
            (generator, anchor_opt), _ = jax.lax.scan(update, carry, jax.random.split(k_up, cfg.generator_updates_per_step))
            return (gs.replace(generator=generator, anchor_opt=anchor_opt, gen_buffer=buf), nxt), tr

        (gs, final), trs = jax.lax.scan(step, (gs, env_state), jax.random.split(k_steps, length))
        # (T, E, ...) -> (E, T, ...): each environment's episode in order.
        trs = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), trs)
        return gs, trs, final.metrics["success"] > 0.5

    def round_(gs: GailState, expert_pool: ring_buffer.RingBuffer):
        key, k_eps, k_disc = jax.random.split(gs.key, 3)
        succ, admitted = [], 0
        for k in jax.random.split(k_eps, cfg.generator_episodes):  # static, small
            gs, trs, success = generator_episode(gs, k)
            expert_pool, n = admit(expert_pool, trs, success)
            admitted = admitted + n
            succ.append(jnp.mean(success.astype(jnp.float32)))
        fresh = (trs.obs.reshape(-1, obs_size), trs.action.reshape(-1, act_size))  # the last episode, unseen by D
        # D's accuracy as gail.accuracy has it, over the group's held-out demos only (not the padding).
        real = jnp.arange(gs.demos.out_obs.shape[0]) < gs.demos.out_n
        expert_right = gail.logit(gs.disc, gs.disc.params, gs.demos.out_obs, gs.demos.out_act) > 0
        acc_expert = jnp.sum(jnp.where(real, expert_right, False).astype(jnp.float32)) / jnp.maximum(jnp.sum(real), 1)
        acc_gen = jnp.mean((gail.logit(gs.disc, gs.disc.params, *fresh) < 0).astype(jnp.float32))

        def disc_step(d, k):
            kp, kn, kg = jax.random.split(k, 3)
            pos, _ = ring_buffer.sample(gs.positives, kp, cfg.batch_size)
            neg, _ = ring_buffer.sample(gs.gen_buffer, kn, cfg.batch_size)
            d, info = gail.update(d, (pos.obs, pos.action), (neg.obs, neg.action), kg)
            return d, info["disc_loss"]

        disc, losses = jax.lax.scan(disc_step, gs.disc, jax.random.split(k_disc, cfg.disc_steps))
        stats = dict(gs.stats)
        stats.update(
            generator_success=jnp.mean(jnp.stack(succ)),
            disc_acc_expert=acc_expert,
            disc_acc_generator=acc_gen,
            disc_loss=losses[-1] if cfg.disc_steps else gs.stats["disc_loss"],
            expert_pool_admitted=jnp.asarray(admitted, jnp.float32),
        )
        gs = gs.replace(disc=disc, key=key, rounds=gs.rounds + 1, admitted_total=gs.admitted_total + admitted, stats=stats)
        return gs, expert_pool

    def add_learner_successes(gs: GailState, cache_data: Transition, success):
        """The learner's successful episodes (episode cache, (E, T, ...)) join D's positives."""
        items = Positive(cache_data.obs, cache_data.action, jnp.ones(cache_data.reward.shape))
        return gs.replace(positives=add_episodes(gs.positives, items, success)[0])

    def stats(gs: GailState):
        pos = gs.positives
        held = jnp.arange(pos.capacity) < pos.size
        share = jnp.sum(jnp.where(held, pos.data.from_learner, 0.0)) / jnp.maximum(pos.size, 1)
        out = {f"gail_{k}": v for k, v in gs.stats.items()}
        out.update(gail_rounds=gs.rounds, gail_positives=pos.size, gail_positives_learner_share=share,
                   gail_expert_pool_admitted_total=gs.admitted_total)  # fmt: skip
        return out

    return Pipeline(init, round_, add_learner_successes, stats, gd)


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
