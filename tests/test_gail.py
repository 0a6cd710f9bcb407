"""NETM's expert pipeline: the experience filter, M_e, the pre-fill, the positives, the generator and a whole
NETM run (test_gail_discriminator.py has the discriminator, test_demos.py the demonstrations)."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from netm_jax import envs, host_loop
from netm_jax.gail import demos
from netm_jax.gail import pipeline as gail_pipeline
from netm_jax.agents.base import Transition
from netm_jax.agents.config import AgentConfig
from netm_jax.gail.config import GailConfig
from netm_jax.gail.rounds import PrefillError, prefill_expert_pool
from netm_jax.replay import ReplayConfig, ring_buffer
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError

OBS, ACT = 30, 3


def _episodes(ids, length=100):
    """Episodes whose every field carries its episode id and step: (E, T, ...)."""
    ids = jnp.asarray(ids, jnp.float32)
    step = jnp.arange(length, dtype=jnp.float32)
    tag = ids[:, None] * 1000 + step[None]
    return Transition(
        jnp.repeat(tag[..., None], OBS, -1),
        jnp.repeat(tag[..., None], ACT, -1),
        tag,
        tag[..., None].repeat(OBS, -1),
        jnp.zeros_like(tag),
    )


def _pool(capacity):
    example = Transition(jnp.zeros(OBS), jnp.zeros(ACT), jnp.zeros(()), jnp.zeros(OBS), jnp.zeros(()))
    return ring_buffer.init(capacity, example)


def test_filter_admits_exactly_the_successful_episodes():
    pool, n = gail_pipeline.admit(_pool(1000), _episodes([0, 1, 2, 3]), jnp.array([True, False, True, False]))
    assert int(n) == 200 and int(pool.size) == 200
    held = np.asarray(pool.data.reward[:200])
    assert np.array_equal(held, np.concatenate([np.arange(100), 2000 + np.arange(100)]))  # episodes 0 and 2, in order
    pool, n = gail_pipeline.admit(pool, _episodes([4, 5]), jnp.array([False, False]))
    assert int(n) == 0 and int(pool.size) == 200


def test_expert_pool_fills_to_capacity_and_evicts_oldest_first():
    pool = _pool(250)
    for i in range(3):  # 300 successful transitions into 250 places
        pool, _ = gail_pipeline.admit(pool, _episodes([i]), jnp.array([True]))
    assert int(pool.size) == 250
    held = set(np.asarray(pool.data.reward).astype(int).tolist())
    oldest = set(range(50))  # episode 0's first 50 steps went first
    assert held == (set(range(100)) - oldest) | set(1000 + np.arange(100)) | set(2000 + np.arange(100))


# -- pre-fill --------------------------------------------------------------------------------


@struct.dataclass
class _FakeReplay:
    pools: tuple


@struct.dataclass
class _FakeGail:
    stats: dict


@struct.dataclass
class _FakeTS:
    replay: _FakeReplay
    gail: _FakeGail


class _OneEpisodePerRound:
    """A stand-in for the learner: each GAIL round admits one successful 100-step episode."""

    def __init__(self):
        self.calls = 0

    def gail_round_parts(self, gail, expert_pool):
        pool, _ = gail_pipeline.admit(expert_pool, _episodes([0]), jnp.array([True]))
        return gail.replace(stats=dict(gail.stats, generator_success=jnp.ones(()))), pool


def _fake_state(seeds, capacity):
    z = jnp.zeros(())
    one = _FakeTS(
        _FakeReplay((_pool(capacity),)),
        _FakeGail({"generator_success": z, "disc_acc_expert": z, "disc_acc_generator": z}),
    )
    return jax.tree.map(lambda x: jnp.stack([x] * seeds), one)


def _netm_config(**gail_kw):
    return TrainConfig(
        replay=ReplayConfig(name="netm", capacity=1000, expert_capacity=10_000), gail=GailConfig(**gail_kw), seeds=2
    )


def test_prefill_stops_when_the_expert_pool_holds_its_target(tmp_path):
    cfg = _netm_config(prefill=10_000, prefill_max_rounds=1000)
    ts, report = prefill_expert_pool(
        cfg, _OneEpisodePerRound(), _fake_state(2, 10_000), tmp_path, progress=False, rounds_per_call=7
    )
    # 100 rounds fill 10,000: one round a call, so it stops there (progress lines every 7 rounds).
    assert report["reached"] and report["rounds"] == 100
    assert np.asarray(ts.replay.pools[0].size).tolist() == [10_000, 10_000]
    assert json.loads((tmp_path / "gail_prefill.json").read_text())["rounds"] == 100


def test_a_signal_during_the_prefill_stops_it_after_its_round():
    """SIGTERM (or Ctrl-C) in the pre-fill: the round in flight finishes, then it returns without a report;
    host_loop.train then stops with host_loop.Interrupted (no checkpoint: a resume runs the pre-fill again)."""
    import os
    import signal
    import types

    from netm_jax.host_loop import stop_on_signals

    from netm_jax.gail.rounds import jit_gail_rounds

    one_round, calls = jit_gail_rounds(_OneEpisodePerRound()), []

    def rounds(ts, n):  # the jitted round, the signal sent from inside the third
        calls.append(n)
        if len(calls) == 3:
            os.kill(os.getpid(), signal.SIGTERM)
        return one_round(ts, n)

    folder = types.SimpleNamespace(interrupted=0)
    cfg = _netm_config(prefill=10_000, prefill_max_rounds=1000)
    with stop_on_signals([folder]):
        ts, report = prefill_expert_pool(
            cfg, None, _fake_state(2, 10_000), progress=False, rounds=rounds, should_stop=lambda: folder.interrupted
        )
    assert report is None and folder.interrupted == signal.SIGTERM
    assert np.asarray(ts.replay.pools[0].size).tolist() == [300, 300]  # three rounds of one 100-step episode
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handlers are given back


def test_prefill_short_of_its_target_errors_or_falls_back():
    cfg = _netm_config(prefill=10_000, prefill_max_rounds=20)
    with pytest.raises(PrefillError, match=r"after 20 rounds .* M_e holds \[2000, 2000\] of 10000"):
        prefill_expert_pool(cfg, _OneEpisodePerRound(), _fake_state(2, 10_000), progress=False)
    cfg = _netm_config(prefill=10_000, prefill_max_rounds=20, fallback="ntm")
    ts, report = prefill_expert_pool(cfg, _OneEpisodePerRound(), _fake_state(2, 10_000), progress=False)
    assert not report["reached"] and np.asarray(ts.replay.pools[0].size).tolist() == [2000, 2000]


def test_prefill_target_must_fit_the_expert_pool():
    with pytest.raises(ConfigError, match=r"gail.prefill=20000 is over replay.expert_capacity=10000"):
        _netm_config(prefill=20_000)


# -- positives: demonstrations, then the learner's successes ---------------------------------


class _ShapeOnlyEnv:
    """What ``gail_pipeline.make`` needs of an env to build init and the positives (no stepping)."""

    def __init__(self, cfg):
        self.cfg = cfg


def _fake_demos(n_episodes, length=100, obs_size=OBS):
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(n_episodes, length, obs_size)).astype(np.float32)
    return demos.Demos(
        obs,
        rng.uniform(-0.1, 0.1, (n_episodes, length, ACT)).astype(np.float32),
        np.zeros((n_episodes, length), np.float32),
        obs,
        {},
        n_episodes,
        0,
    )


def test_positives_are_the_demonstrations_then_include_the_learners_successes():
    env_cfg = envs.make_config("static", "osr", "mjx")
    cfg = GailConfig(bc_steps=2, disc_hidden=(8, 8), positive_capacity=2000, held_out=0.2)
    pipe = gail_pipeline.make(cfg, AgentConfig(hidden=(8,)), _ShapeOnlyEnv(env_cfg), _fake_demos(5))
    gs = pipe.init(jax.random.PRNGKey(0))
    stats = pipe.stats(gs)
    assert int(stats["gail_positives"]) == 400  # 4 of 5 demo episodes train D, 1 is held out
    assert float(stats["gail_positives_learner_share"]) == 0.0
    cache = _episodes([7, 8, 9])
    gs = pipe.add_learner_successes(gs, cache, jnp.array([True, False, True]))
    stats = pipe.stats(gs)
    assert int(stats["gail_positives"]) == 600
    assert np.isclose(float(stats["gail_positives_learner_share"]), 200 / 600)
    learner_rows = np.asarray(gs.positives.data.obs[400:600, 0])
    assert np.array_equal(learner_rows, np.concatenate([7000 + np.arange(100), 9000 + np.arange(100)]))


class _PointEnv:
    """A jnp stand-in for the MJX env (the pipeline needs reset/step and metrics["success"]):
    obs drift by the action, success when the first coordinate ends above 0. Compiles in a second."""

    @struct.dataclass
    class State:
        obs: jax.Array
        reward: jax.Array
        metrics: dict

    def __init__(self, cfg):
        self.cfg = cfg

    def reset(self, key):
        return self.State(0.1 * jax.random.normal(key, (OBS,)), jnp.zeros(()), {"success": jnp.zeros(())})

    def step(self, state, action):
        obs = state.obs.at[:ACT].add(action)
        return self.State(obs, -jnp.abs(obs[0]), {"success": (obs[0] > 0).astype(jnp.float32)})


def _anchor_round(**kw):
    env_cfg = envs.make_config("static", "osr", "mjx", episode_length=5, success_window=2)
    cfg = GailConfig(
        num_envs=2,
        bc_steps=3,
        disc_hidden=(8, 8),
        disc_steps=1,
        batch_size=8,
        generator_capacity=100,
        positive_capacity=1000,
        **kw,
    )
    pipe = gail_pipeline.make(cfg, AgentConfig(hidden=(8,)), _PointEnv(env_cfg), _fake_demos(3, length=5), batch_size=4)
    gs0 = pipe.init(jax.random.PRNGKey(0))
    gs1, _ = jax.jit(pipe.round)(gs0, _pool(1000))
    return gs0, gs1


def test_generator_anchor_has_its_own_adam_state_and_the_temperature_starts_low():
    gs0, gs1 = _anchor_round(generator_actor_delay=0, generator_bc_lr=1e-3, generator_init_alpha=0.01)
    assert np.isclose(float(jnp.exp(gs0.generator.log_alpha)), 0.01)

    # Adam's step count comes first
    def count(opt):
        return int(jax.tree.leaves(opt)[0])

    # 5 steps x 1 update: the actor's Adam state saw the 3 warm-start BC steps and the 5 RL steps
    # only; the anchor's own state saw exactly its 5 BC steps.
    assert count(gs0.anchor_opt) == 0 and count(gs1.anchor_opt) == 5
    assert count(gs0.generator.actor_opt) == 3 and count(gs1.generator.actor_opt) == 3 + 5
    changed = [
        not np.array_equal(a, b)
        for a, b in zip(jax.tree.leaves(gs0.generator.actor_params), jax.tree.leaves(gs1.generator.actor_params))
    ]
    assert all(changed)


@pytest.mark.parametrize("generator_algo", ["sac", "ddpg"])
def test_generator_algorithm_is_its_own_not_the_learners(generator_algo):
    # A DDPG learner: the generator is SAC unless gail.generator_algo says otherwise.
    env_cfg = envs.make_config("static", "osr", "mjx", episode_length=5, success_window=2)
    cfg = GailConfig(num_envs=2, bc_steps=1, disc_hidden=(8, 8), generator_algo=generator_algo)
    pipe = gail_pipeline.make(
        cfg, AgentConfig(algo="ddpg", hidden=(8,)), _PointEnv(env_cfg), _fake_demos(3, length=5), batch_size=4
    )
    generator = pipe.init(jax.random.PRNGKey(0)).generator
    assert generator.config.algo == generator_algo
    assert hasattr(generator, "log_alpha") == (generator_algo == "sac")


def test_generator_actor_and_anchor_stay_fixed_while_held():
    gs0, gs1 = _anchor_round(generator_actor_delay=1000, generator_bc_lr=1e-3)
    for a, b in zip(
        jax.tree.leaves((gs0.generator.actor_params, gs0.anchor_opt, gs0.generator.log_alpha)),
        jax.tree.leaves((gs1.generator.actor_params, gs1.anchor_opt, gs1.generator.log_alpha)),
    ):
        assert np.array_equal(a, b)
    assert not all(
        np.array_equal(a, b)
        for a, b in zip(jax.tree.leaves(gs0.generator.critic_params), jax.tree.leaves(gs1.generator.critic_params))
    )


def test_netm_trains_end_to_end_with_prefill_and_gail_rounds(tmp_path):
    from netm_jax import cli, config_io
    from netm_jax.logger import read_metrics

    demo_path = tmp_path / "demos.npz"
    rc = cli.main(
        [
            "demos",
            "--scenario",
            "static",
            "--dynamics",
            "kinematic",
            "--episodes",
            "40",
            "--episode-length",
            "30",
            "--out",
            str(demo_path),
        ]
    )
    assert rc == 0 and demo_path.is_file()
    # The file's demos were judged by the 10-step success window; the run's filter uses 2, which
    # the cloned tiny generator meets often enough for a short pre-fill.
    # fk="chain": the same frames within 2e-6 (test_chain_fk), half the MJX compile on CI's CPU.
    env = envs.make_config(
        "static", "osr", "mjx", dynamics="kinematic", episode_length=30, success_window=2, fk="chain"
    )
    cfg = TrainConfig(
        env=env,
        agent=AgentConfig(hidden=(32, 32)),
        replay=ReplayConfig(name="netm", capacity=500, expert_capacity=120),
        gail=GailConfig(
            demos=str(demo_path),
            num_envs=4,
            prefill=60,
            bc_steps=500,
            disc_hidden=(16, 16),
            disc_steps=2,
            batch_size=16,
            every=2,
            generator_capacity=400,
            positive_capacity=1500,
            prefill_max_rounds=20,
        ),
        episodes=4,
        seeds=2,
        batch_size=8,
        warmup_steps=30,
        chunk_episodes=3,
    )
    out = tmp_path / "run"
    host_loop.train(cfg, str(out), progress=False)
    prefill = json.loads((out / "gail_prefill.json").read_text())
    assert prefill["reached"] and min(prefill["expert_pool_size"]) >= 60
    m = read_metrics(out)
    # chunk_episodes=3 is rounded up to 4 (a multiple of gail.every): rounds after episodes 2 and 4.
    assert m["gail_rounds"][:, 0].tolist() == [prefill["rounds"]] * 2
    assert (m["gail_rounds"][:, -1] == prefill["rounds"] + 1).all()
    assert (m["pool_expert_size"] >= 60).all()
    for k in (
        "gail_generator_success",
        "gail_disc_acc_expert",
        "gail_disc_acc_generator",
        "gail_positives_learner_share",
    ):
        assert np.isfinite(m[k]).all() and k in m
    assert config_io.from_dict(json.loads((out / "config.json").read_text())).gail.demos == str(demo_path)
