"""The training loop: vmap over seeds equals separate runs; the CPU loop equals the MJX loop."""

import json
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from netm_jax import envs, host_loop, train
from netm_jax.agents.config import AgentConfig
from netm_jax.replay import ReplayConfig
from netm_jax.agents.base import Transition
from netm_jax.cpu_loop import learner_call
from netm_jax.learner import make_learner
from netm_jax.train import make_train
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError


def capacity_copies(hlo: str, capacity: int) -> int:
    """Copies of capacity-sized arrays in a compiled program (plain copies and copy fusions): a replay
    buffer copied instead of written in place (ring_buffer.add's note)."""
    shape = rf"\w+\[[^\]]*\b{capacity}\b[^\]]*\]\S*"
    return sum(
        1
        for line in hlo.splitlines()
        if re.search(rf"= {shape} copy\(", line) or re.search(rf"%\S*copy\S* = {shape} fusion\(", line)
    )


def tiny(backend="mjx", **kw):
    # fk="chain": the same frames within 2e-6 (test_chain_fk), half the MJX compile on CI's CPU; the CPU backend
    # ignores it (MuJoCo C's own kinematics). fk="mjx" in training stays covered by test_gail_schedule's MJX runs.
    env = envs.make_config(
        "static", "osr", backend, dynamics="kinematic", episode_length=6, success_window=2, fk="chain"
    )
    base = dict(
        env=env,
        agent=AgentConfig(algo="sac", hidden=(16,)),
        replay=ReplayConfig(capacity=200),
        episodes=3,
        seeds=2,
        batch_size=8,
        warmup_steps=8,
        chunk_episodes=2,
    )
    base.update(kw)
    return TrainConfig(**base)


@pytest.fixture(scope="module")
def mjx_runs():
    cfg = tiny()
    train = make_train(cfg)
    keys = jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)])
    both = jax.jit(jax.vmap(train))(keys)
    single = jax.jit(train)
    separate = [single(keys[0]), single(keys[1])]
    return cfg, both, separate


def test_vmap_over_seeds_equals_separate_runs(mjx_runs):
    _, (state, metrics), separate = mjx_runs
    for i, (s_i, m_i) in enumerate(separate):
        for k in ("reward", "accuracy", "critic_loss", "actor_loss", "temperature"):
            assert np.allclose(metrics[k][i], m_i[k], rtol=1e-4, atol=1e-5), k
        for a, b in zip(jax.tree.leaves(state.agent.actor_params), jax.tree.leaves(s_i.agent.actor_params)):
            assert np.allclose(a[i], b, rtol=1e-4, atol=1e-6)
    assert metrics["updates"][0, -1] > 0  # past the warm-up, updates ran
    assert not np.allclose(metrics["reward"][0], metrics["reward"][1])  # seeds differ


@pytest.mark.parametrize(
    "seeds, loop", [(2, "host"), (1, "host"), (2, "jit")], ids=["vmapped", "one_seed", "jitted_loop"]
)
def test_cpu_backend_loop_trains_like_the_mjx_loop(mjx_runs, tmp_path, seeds, loop):
    # seeds=1: seed 0's key is the same as in the two-seed MJX run. loop="jit": the mjx backend's chunks
    # around the callback env (its IK on the hinge chain, its frames MuJoCo C's).
    cfg, (_, metrics), _ = mjx_runs
    host_loop.train(tiny("cpu", seeds=seeds, cpu_loop=loop), str(tmp_path / "cpu"), progress=False)
    rows = [json.loads(line) for line in (tmp_path / "cpu" / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == seeds * cfg.episodes
    for r in rows:
        expect = metrics["reward"][r["seed"], r["episode"] - 1]
        assert np.isclose(r["reward"], expect, rtol=2e-3), (r, expect)
        assert np.isclose(
            r["critic_loss"], metrics["critic_loss"][r["seed"], r["episode"] - 1], rtol=2e-3, atol=1e-5
        ), r


@pytest.mark.parametrize("keep", ["select", "always"])  # the program in the warm-up's last episode, and past it
@pytest.mark.parametrize("replay", ["uniform", "per"])  # the two that had the copies (NTM and NETM had none here)
def test_the_one_seed_learner_writes_the_replay_in_place(replay, keep):
    # At one seed a one-item add used to become a dynamic-update-slice that XLA's CPU fusion copied into
    # the sample's gather: six copies of capacity-sized fields a call (ring_buffer.add's note). 777 is
    # a capacity no other array shares.
    cfg = tiny("cpu", seeds=1, episodes=200, replay=ReplayConfig(name=replay, capacity=777))
    assert cfg.replay_allocated().capacity == 777  # the run stores 1,200 transitions: the whole capacity
    learner = make_learner(cfg, cfg.env.observation_size, None)
    ts = train.initial_state(cfg, None)
    obs = jnp.zeros((1, 1, cfg.env.observation_size))
    tr = Transition(obs, jnp.zeros((1, 1, 3)), jnp.zeros((1, 1)), obs, jnp.zeros((1, 1)))
    hlo = learner_call(learner, keep=keep).lower(ts, tr, jax.random.split(jax.random.PRNGKey(0), 1)).compile().as_text()
    assert capacity_copies(hlo, 777) == 0


def test_updates_per_step_and_num_envs(tmp_path):
    cfg = tiny(num_envs=3, updates_per_step=2, episodes=2, seeds=1, chunk_episodes=2)
    summary = host_loop.train(cfg, str(tmp_path / "run"), progress=False)
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    # Episode 1: 18 env steps (3 envs x 6); updates start at step 8 -> steps 9..18 of 3 each: 4 env steps x 2.
    assert rows[0]["replay_size"] == 18 and rows[1]["replay_size"] == 36
    assert rows[0]["updates"] == 2 * 4 and rows[1]["updates"] == 2 * 6
    assert summary["episodes"] == 2


def test_bad_training_configs():
    with pytest.raises(ConfigError, match=r"batch_size=300 is out of range: allowed in \[1, 200\]"):
        tiny(batch_size=300)
    with pytest.raises(ConfigError, match="episodes=0"):
        tiny(episodes=0)
    with pytest.raises(ConfigError, match="cpu backend's host loop runs one environment per agent"):
        tiny("cpu", num_envs=4)
    assert tiny("cpu", num_envs=4, cpu_loop="jit").num_envs == 4  # the jitted loop vmaps the callback env over them
    with pytest.raises(ConfigError, match=r"needs .* GiB"):  # a run long enough to fill its buffers
        tiny(replay=ReplayConfig(capacity=10**9), seeds=48, episodes=2 * 10**8)
    assert tiny(replay=ReplayConfig(capacity=10**9), seeds=48).replay_allocated().capacity == 18  # 3 episodes of 6


@pytest.mark.parametrize(
    "stops, message",
    [
        ({"stop_accuracy": 62.69}, r"stop_accuracy=62.69 is out of range: allowed in \(0.0, 1.0\]"),
        ({"stop_after": 0}, r"stop_after=0 is out of range: allowed in \[1, inf\]"),
    ],
)
def test_bad_early_stops_are_refused_before_the_run_folder(stops, message, tmp_path):
    """The early stops are checked before anything is written: an existing run under --overwrite stays."""
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "kept.txt").write_text("x")
    with pytest.raises(ConfigError, match=message):
        host_loop.train(tiny(), str(tmp_path / "run"), overwrite=True, **stops)
    assert (tmp_path / "run" / "kept.txt").read_text() == "x"
