"""Reward sweeps: groups of seeds with their own reward constants in one program (the GSR
ablations' nine variants as one run). Each group must train as a run of its own with those
constants would; the constants ride in the env state and enter nothing but the reward."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from netm_jax import envs, host_loop, rewards, train
from netm_jax.agents.config import AgentConfig
from netm_jax.logger import read_metrics
from netm_jax.replay import ReplayConfig
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError


def _cfg(episodes=2, **reward):
    env = envs.make_config("dynamic", "gsr", "cpu", dynamics="kinematic", episode_length=5, success_window=2, **reward)
    return TrainConfig(
        env=env,
        agent=AgentConfig(hidden=(16,)),
        replay=ReplayConfig(capacity=100),
        episodes=episodes,
        seeds=1,
        batch_size=8,
        warmup_steps=6,
        chunk_episodes=1,
    )


def test_traced_constants_give_the_configs_reward():
    """with_values under jit equals a RewardConfig built with those constants, term by term (hand case:
    the velocity and repulsion terms both active)."""
    base = rewards.RewardConfig(name="gsr")
    args = (0.08, 0.1, 0.02, jnp.array([0.1, 0.0, -0.2]), jnp.array([0.0, 0.05, 0.0]))
    for values in ({"c3": 0.0}, {"n": 15.0, "c2": 30.0}, {"tau": 0.0, "delta": 0.0}):
        want, want_terms = rewards.reward(dataclasses.replace(base, **values), *args)
        got, got_terms = jax.jit(lambda v: rewards.reward(rewards.with_values(base, v), *args))(values)
        np.testing.assert_allclose(got, want, rtol=1e-6)
        for k in want_terms:
            np.testing.assert_allclose(got_terms[k], want_terms[k], rtol=1e-6, atol=1e-7)
    # by hand: c3 = 0 drops the velocity term -10 * (0.1^2 + 0.05^2 + 0.2^2) = -0.525 and nothing else
    full, _ = rewards.reward(base, *args)
    no_vel, _ = rewards.reward(rewards.with_values(base, {"c3": 0.0}), *args)
    np.testing.assert_allclose(no_vel - full, 0.525, rtol=1e-5)
    assert rewards.with_values(base, None) is base and rewards.with_values(base, {}) is base


def test_an_env_with_values_scores_like_an_env_built_with_them(cpu_env_factory):
    """The CPU env's reset takes the constants and its steps score with them; everything but the
    reward and its terms is unchanged."""
    base = cpu_env_factory("dynamic", "gsr")
    own = envs.make("dynamic", "gsr", "cpu", c3=0.0, tau=0.0)
    key = jax.random.PRNGKey(7)
    a, b = base.reset(key, None, {"c3": 0.0, "tau": 0.0}), own.reset(key)
    plain = base.reset(key)
    for action in ([0.05, 0.0, 0.02], [-0.03, 0.04, 0.0], [0.0, -0.05, 0.05]):
        a, b, plain = base.step(a, np.array(action)), own.step(b, np.array(action)), base.step(plain, np.array(action))
        np.testing.assert_allclose(a.reward, b.reward, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(a.obs, plain.obs)
        assert float(a.info["reward_terms"]["velocity"]) == 0.0 != float(plain.info["reward_terms"]["velocity"])
    np.testing.assert_allclose(a.metrics["episode_reward"], b.metrics["episode_reward"], rtol=1e-5)


def test_groups_and_their_constants():
    cfg = _cfg().replace(seeds=6, reward_sweep=({}, {"c3": 0.0}, {"n": 15.0}))
    labels = cfg.group_labels()
    assert [g["reward"] for g in labels] == [{}, {"c3": 0.0}, {"n": 15.0}] and cfg.per_group() == 2
    values = train.reward_values_of(cfg)
    assert (
        values(0) == {"c3": 10.0, "n": 35.0}
        and values(3) == {"c3": 0.0, "n": 35.0}
        and values(5) == {"c3": 10.0, "n": 15.0}
    )
    traced = jax.jit(lambda i: values(i))(jnp.int32(5))
    assert float(traced["n"]) == 15.0 and float(traced["c3"]) == 10.0
    both = cfg.replace(seeds=12, scenario_sweep=("static", "dynamic"))  # the reward sweep nests innermost
    assert [(g["scenario"], g["reward"]) for g in both.group_labels()][2:4] == [
        ("static", {"n": 15.0}),
        ("dynamic", {}),
    ]
    assert train.reward_values_of(_cfg())(0) is None


def test_bad_reward_sweeps_are_refused_naming_the_entry():
    with pytest.raises(
        ConfigError, match=r"reward_sweep\[1\]: 'eps' cannot vary within a run; allowed: c1, c2, c3, n, tau, delta"
    ):
        _cfg().replace(seeds=2, reward_sweep=({}, {"eps": 0.1}))
    with pytest.raises(ConfigError, match=r"reward_sweep\[0\]: reward.n=0.0 is out of range"):
        _cfg().replace(seeds=2, reward_sweep=({"n": 0.0}, {}))
    with pytest.raises(ConfigError, match=r"reward_sweep\[0\] must be a mapping"):
        _cfg().replace(seeds=1, reward_sweep=("c3",))
    with pytest.raises(ConfigError, match="reward_sweep must be a list of mappings"):
        _cfg().replace(reward_sweep={"c3": 0.0})
    with pytest.raises(ConfigError, match="seeds=3 must be a multiple of the 2 groups"):
        _cfg().replace(seeds=3, reward_sweep=({}, {"c3": 0.0}))
    with pytest.raises(ConfigError, match="reward_sweep is not supported with replay 'netm'"):
        _cfg().replace(seeds=2, replay=ReplayConfig(name="netm", capacity=100), reward_sweep=({}, {"c3": 0.0}))


def test_a_reward_sweep_run_equals_one_run_per_group(tmp_path):
    """Two groups of one seed in one run, against runs of their own (same seed), CPU backend; and
    the config round-trips through the run folder (the sweep is part of the resolved config)."""
    sweep = _cfg().replace(seeds=2, reward_sweep=({}, {"c3": 0.0, "delta": 0.0}))
    summary = host_loop.train(sweep, str(tmp_path / "sweep"), progress=False)
    assert [g["reward"] for g in summary["groups"]] == [{}, {"c3": 0.0, "delta": 0.0}]
    m = read_metrics(tmp_path / "sweep")
    for i, changes in enumerate(sweep.reward_sweep):
        host_loop.train(_cfg(**changes), str(tmp_path / f"own{i}"), progress=False)
        o = read_metrics(tmp_path / f"own{i}")
        for k in ("reward", "accuracy", "critic_loss", "actor_loss"):
            np.testing.assert_allclose(m[k][i], o[k][0], rtol=1e-4, atol=1e-6, err_msg=f"group {i} {k}")
    assert not np.allclose(m["reward"][0], m["reward"][1])  # the constants did change the reward
    resumed = host_loop.train(None, str(tmp_path / "sweep"), progress=False, resume=True, episodes=3)
    assert resumed["episodes"] == 3 and [g["reward"] for g in resumed["groups"]] == [{}, {"c3": 0.0, "delta": 0.0}]
