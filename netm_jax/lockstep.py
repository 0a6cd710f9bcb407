"""Several runs' learners in one program, stepping together through one batched environment.

At the paper's protocol the GPU is latency-bound: a training step costs about the number of
kernels it launches. Run one after another, the Table 2 grid's eight programs would each launch
the environment's kernels (IK, frames, distances, task) every step. Here the runs' agents share one
``vmap``-ed environment step: each time step, every learner acts on its own slice of the
observations, the environment steps all agents at once, and every learner learns from its slice.
Runs of one algorithm and its settings go further and act and update as one batch
(:func:`share_groups`): their replays differ in kind and shape, so each run stores into and draws
from its own, but one policy and one gradient update serve all their agents.

    init, run = make_lockstep([cfg_a, cfg_b])          # configs that share their env config
    tss = init()                                       # one TrainState per run (seeds leading)
    tss, metrics = jit_run(run)(tss, 5)                # metrics[i]: run i's (seeds, 5)

Each run's agents get the same keys, states and metrics as in a program of their own
(``train.make_episodes``), up to float rounding where XLA batches the environment differently
(``tests/test_lockstep.py``). Episodes only, as ``make_episodes``: NETM's GAIL rounds run as
calls of their own between blocks of episodes (``chunks.run_blocks``).
"""

from __future__ import annotations

import dataclasses
from typing import Optional, Sequence

import jax
import jax.numpy as jnp

from netm_jax import config_io
from netm_jax.agents.base import Transition
from netm_jax.gail import pipeline as gail_pipeline
from netm_jax.learner import LOSSES, make_learner
from netm_jax.train import make_env, reset_kwargs_of, seed_keys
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
            raise ConfigError(
                f"make_lockstep: config {i}'s env differs from config 0's in {', '.join('env.' + k for k in diff)}; "
                "runs in one program share one environment"
            )
        if c.num_envs != configs[0].num_envs:
            raise ConfigError(
                f"make_lockstep: config {i} has num_envs={c.num_envs}, config 0 {configs[0].num_envs}; they must be "
                "equal"
            )
    if configs[0].env.backend != "mjx":
        raise ConfigError("make_lockstep runs the MJX backend (env.backend='mjx')")
    # A reward sweep's envs carry their constants in their state: the runs' states concatenate
    # only where every run carries the same ones (or none).
    carried = [sorted(set().union(*c.reward_sweep)) for c in configs]
    if any(k != carried[0] for k in carried):
        raise ConfigError(
            f"make_lockstep: the runs' reward_sweep constants differ ({carried}); runs in one program carry the same "
            "ones"
        )


def check_trainable_together(configs: Sequence[TrainConfig]) -> None:
    """What the lockstep grid needs beyond one environment: runs that also end together."""
    check_shared_env(configs)
    lengths = {c.episodes for c in configs}
    if len(lengths) > 1:
        raise ConfigError(
            f"train_lockstep: the runs' episodes differ ({sorted(lengths)}); runs in one program end together"
        )


def _concat(trees):
    return jax.tree.map(lambda *x: jnp.concatenate(x, axis=0), *trees)


def share_groups(learners) -> list[list[int]]:
    """The runs, by index, in groups whose learners share one act and one update (``StepParts.share``:
    the same algorithm, agent config, batch, updates a step and warm-up), in order of first appearance."""
    groups: dict[str, list[int]] = {}
    for i, lr in enumerate(learners):
        groups.setdefault(lr.parts.share, []).append(i)
    return list(groups.values())


@dataclasses.dataclass(frozen=True)
class _Layout:
    """Where each run's agents sit among all the program's agents, and which runs share a group."""

    sizes: tuple  # each run's agents (its seeds)
    groups: tuple  # the share groups, each a tuple of run indices

    def take(self, tree, i):
        """Run i's agents of a tree over all agents."""
        start = sum(self.sizes[:i])
        return jax.tree.map(lambda x: x[start : start + self.sizes[i]], tree)

    def pieces(self, tree, members):
        """A group's tree, concatenated in its runs' order, back into each run's."""
        bounds = [sum(self.sizes[j] for j in members[:k]) for k in range(len(members) + 1)]
        return [jax.tree.map(lambda x: x[bounds[k] : bounds[k + 1]], tree) for k in range(len(members))]


def _make_reset_all(env, resets, layout: _Layout):
    """``reset_all(tss, reset_keys)``: every agent's envs reset, in run order (reset_keys: each run's
    (seeds_i, num_envs, key)). Runs whose resets take the same keyword arguments (a scenario sweep's flag,
    a reward sweep's constants) reset as one batch: traced once a run, the reset (forward kinematics and
    the first distances) was about a third of a four-run program's operations."""
    reset_groups: dict = {}
    for i, kw in enumerate(resets):
        reset_groups.setdefault(jax.tree.structure(kw(0)), []).append(i)

    def reset_all(tss, reset_keys):
        per_run = [None] * len(tss)
        for members in reset_groups.values():
            kw = _concat([jax.vmap(resets[i])(tss[i].seed_index) for i in members])
            keys = _concat([reset_keys[i] for i in members])
            es = jax.vmap(lambda rk, k: jax.vmap(lambda key: env.reset(key, **k))(rk))(keys, kw)
            for i, piece in zip(members, layout.pieces(es, members)):
                per_run[i] = piece
        return _concat(per_run)

    return reset_all


def _learn_group(learners, layout: _Layout, g: int, tss, agents, transitions, learn_keys):
    """Group g's step: each run stores its transitions and draws its batches; one update for all its agents."""
    members = layout.groups[g]
    p = learners[members[0]].parts  # one group's pieces serve all its runs' agents
    guards, dos = {}, {}
    for i in members:
        ts, guards[i] = jax.vmap(learners[i].store)(tss[i], transitions[i])
        tss[i], dos[i] = jax.vmap(learners[i].parts.begin_update)(ts)
    do = jnp.concatenate([dos[i] for i in members])
    if p.updates_per_step == 0:
        return tss, agents, {i: jax.vmap(p.step_info)(None, dos[i], guards[i]) for i in members}

    def one(carry, keys):  # one update of every agent in the group; keys: each run's (seeds_i, key)
        agents, replays = carry
        drawn = [jax.vmap(learners[i].parts.draw)(r, k) for i, r, k in zip(members, replays, keys)]
        batch, weights = (_concat([d[j] for d in drawn]) for j in (1, 2))
        agents, info = jax.vmap(p.agent_update)(agents, batch, weights, do)
        replays = [
            jax.vmap(learners[i].parts.after_update)(d[0], d[3], inf, dos[i])
            for i, d, inf in zip(members, drawn, layout.pieces(info, members))
        ]
        return (agents, replays), {k: info[k] for k in LOSSES}

    # Each agent's update keys as its own program splits them: (updates, seeds_i, key) for the scan.
    n = p.updates_per_step
    keys = tuple(jnp.swapaxes(jax.vmap(lambda k: jax.random.split(k, n))(learn_keys[i]), 0, 1) for i in members)
    (agents, replays), losses = jax.lax.scan(one, (agents, [tss[i].replay for i in members]), keys)
    for i, r in zip(members, replays):
        tss[i] = tss[i].replace(replay=r)
    losses = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), losses)  # (agents, updates)
    infos = {i: jax.vmap(p.step_info)(lo, dos[i], guards[i]) for i, lo in zip(members, layout.pieces(losses, members))}
    return tss, agents, infos


def _act_all(learners, layout: _Layout, tss, es, agents, act_keys):
    """Every run's actions, each group's agents acting as one batch."""
    actions = [None] * len(tss)
    for members, a in zip(layout.groups, agents):
        p = learners[members[0]].parts
        acts = jax.vmap(p.act)(
            a,
            _concat([tss[i].env_steps for i in members]),
            _concat([layout.take(es.obs, i) for i in members]),
            _concat([act_keys[i] for i in members]),
        )
        for i, piece in zip(members, layout.pieces(acts, members)):
            actions[i] = piece
    return actions


def _make_episode(env, learners, layout: _Layout, reset_all):
    def step(carry, keys):
        tss, es, agents = carry
        tss, agents = list(tss), list(agents)
        split = [jax.vmap(jax.random.split)(k) for k in keys]  # each agent's (k_act, k_learn), as in train
        with jax.named_scope("agent_act"):  # labels for benchmarks/step_profile.py
            actions = _act_all(learners, layout, tss, es, agents, [s[:, 0] for s in split])
        with jax.named_scope("env_step"):
            nxt = jax.vmap(jax.vmap(env.step))(es, jnp.concatenate(actions, axis=0))
        transitions = [
            Transition(
                layout.take(es.obs, i),
                actions[i],
                layout.take(nxt.reward, i),
                layout.take(nxt.obs, i),
                jnp.zeros_like(layout.take(nxt.reward, i)),
            )
            for i in range(len(tss))
        ]
        infos = [None] * len(tss)
        with jax.named_scope("learn"):
            for g in range(len(layout.groups)):
                tss, agents[g], group_infos = _learn_group(
                    learners, layout, g, tss, agents[g], transitions, [s[:, 1] for s in split]
                )
                for i, info in group_infos.items():
                    infos[i] = info
        return (tss, nxt, agents), infos

    def episode(tss, _):
        keyed = [jax.vmap(lr.episode_keys)(ts) for lr, ts in zip(learners, tss)]
        tss = [k[0] for k in keyed]
        es = reset_all(tss, [k[1] for k in keyed])
        step_keys = tuple(jnp.swapaxes(k[2], 0, 1) for k in keyed)  # (T, seeds_i, key): scanned over T
        # Each group's agents, concatenated once an episode and held so through its steps.
        agents = [_concat([tss[i].agent for i in members]) for members in layout.groups]
        tss = [ts.replace(agent=None) for ts in tss]
        (tss, es, agents), infos = jax.lax.scan(step, (tss, es, agents), step_keys)
        tss = list(tss)
        for members, a in zip(layout.groups, agents):
            for i, piece in zip(members, layout.pieces(a, members)):
                tss[i] = tss[i].replace(agent=piece)
        ends = [
            jax.vmap(lr.end_episode)(
                ts, layout.take(es.metrics, i), jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), info)
            )
            for i, (lr, ts, info) in enumerate(zip(learners, tss, infos))
        ]
        return [e[0] for e in ends], [e[1] for e in ends]

    return episode


def make_lockstep(
    configs: Sequence[TrainConfig], pipelines: Optional[Sequence] = None, env=None, learners: Optional[Sequence] = None
):
    """(init() -> tuple of TrainStates, run(tss, n_episodes static) -> (tss, tuple of metrics
    (seeds_i, n))) for the runs ``configs``, their agents stepping one environment together.
    ``pipelines``: each run's NETM pipeline (``gail.pipeline.for_run``; built when not given);
    ``learners``: each run's ``learner.make_learner`` (reuse the caller's; built when not given).

    Runs whose learners share an algorithm and its settings (:func:`share_groups`: Table 2's four
    SAC runs, whatever their replay) act and update as one batch: one ``vmap`` of the policy and one
    of the gradient update over all their agents, each run drawing its batch from its own replay.
    During an episode their agent states are held concatenated, so a step launches one act's and
    one update's kernels a group, not a run."""
    configs = list(configs)
    check_shared_env(configs)
    env = make_env(configs[0]) if env is None else env
    if learners is None:
        pipelines = [gail_pipeline.for_run(c) for c in configs] if pipelines is None else list(pipelines)
        learners = [make_learner(c, env.observation_size, p) for c, p in zip(configs, pipelines)]
    layout = _Layout(tuple(c.seeds for c in configs), tuple(tuple(g) for g in share_groups(learners)))
    episode = _make_episode(env, learners, layout, _make_reset_all(env, [reset_kwargs_of(c) for c in configs], layout))

    def init():
        return tuple(jax.vmap(lr.init)(seed_keys(c), jnp.arange(c.seeds)) for lr, c in zip(learners, configs))

    def run(tss, n_episodes: int):
        tss, ms = jax.lax.scan(episode, list(tss), None, length=n_episodes)
        return tuple(tss), tuple(
            jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), m) for m in ms
        )  # (seeds_i, n) as jit_chunk's

    return init, run


def jit_run(run):
    """``make_lockstep``'s ``run`` jitted the one way every caller (training, the precompile sibling,
    the benchmarks) compiles it: episodes static, the states donated. A sibling's compiled program
    loads into the trainer only if both jitted it alike, so this is the one place that says how."""
    return jax.jit(run, static_argnums=1, donate_argnums=0)


__all__ = ["make_lockstep", "jit_run", "share_groups", "check_shared_env", "check_trainable_together"]
