"""NETM's GAIL schedule run as separate calls (the host loop: learner episodes, then one GAIL round,
each its own program) equals the one-program chunk of ``make_chunk`` (what ``make_train`` runs),
on a pure-jnp stand-in env that compiles in seconds."""

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from test_gail import OBS, _fake_demos

from netm_jax import envs, sharding, train
from netm_jax.agents.config import AgentConfig
from netm_jax.chunks import run_blocks
from netm_jax.gail import pipeline as gail_pipeline
from netm_jax.gail.config import GailConfig
from netm_jax.gail.rounds import gail_parts, gail_round, gail_rounds, jit_gail_rounds
from netm_jax.learner import make_learner
from netm_jax.replay import ReplayConfig
from netm_jax.train_config import TrainConfig

LENGTH = 5


class _TaskEnv:
    """obs drift by the action; success, accuracy and the episode reward from the first coordinate."""

    @struct.dataclass
    class State:
        obs: jax.Array
        reward: jax.Array
        metrics: dict

    observation_size = OBS

    def __init__(self, cfg):
        self.cfg = cfg

    def reset(self, key, dynamic=None):
        z = jnp.zeros(())
        return self.State(
            0.1 * jax.random.normal(key, (OBS,)),
            z,
            {"success": z, "episode_reward": z, "accuracy": z, "safe_rate": z + 1},
        )

    def step(self, state, action):
        obs = state.obs.at[:3].add(action)
        reward = -jnp.abs(obs[0])
        up = (obs[0] > 0).astype(jnp.float32)
        m = {
            "success": up,
            "episode_reward": state.metrics["episode_reward"] + reward,
            "accuracy": up,
            "safe_rate": state.metrics["safe_rate"],
        }
        return self.State(obs, reward, m)


def test_runner_blocks_equal_the_one_program_chunk():
    env_cfg = envs.make_config("static", "osr", "mjx", episode_length=LENGTH, success_window=2)
    cfg = TrainConfig(
        env=env_cfg,
        agent=AgentConfig(hidden=(8,)),
        replay=ReplayConfig(name="netm", capacity=64, expert_capacity=64),
        gail=GailConfig(
            num_envs=2,
            bc_steps=2,
            prefill=16,
            every=2,
            disc_hidden=(8, 8),
            disc_steps=1,
            batch_size=8,
            generator_capacity=32,
            positive_capacity=64,
        ),
        seeds=2,
        episodes=5,
        warmup_steps=3,
        batch_size=4,
    )
    env = _TaskEnv(env_cfg)
    pipe = gail_pipeline.make(cfg.gail, cfg.agent, env, _fake_demos(3, length=LENGTH), batch_size=cfg.batch_size)
    learner = make_learner(cfg, OBS, pipe)
    init, chunk = train.make_chunk(cfg, env=env, pipeline=pipe, learner=learner)
    _, episodes = train.make_episodes(cfg, env=env, pipeline=pipe, learner=learner)
    ts0 = jax.jit(jax.vmap(init))(jax.random.split(jax.random.PRNGKey(0), 2))

    # the calls donate their state
    def copy(t):
        return jax.tree.map(jnp.copy, t)

    # 5 episodes, every=2: rounds after episodes 2 and 4, the fifth without one.
    want_ts, want_m = sharding.jit_chunk(chunk)(copy(ts0), 5)
    got_ts, got_m = run_blocks(sharding.jit_chunk(episodes), jit_gail_rounds(learner), copy(ts0), 5, 2)
    assert int(got_ts.gail.rounds[0]) == 2 == int(want_ts.gail.rounds[0])
    for k in want_m:
        np.testing.assert_allclose(np.asarray(got_m[k]), np.asarray(want_m[k]), rtol=1e-5, atol=1e-6, err_msg=k)
    for a, b in zip(jax.tree.leaves(got_ts), jax.tree.leaves(want_ts)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


def test_run_blocks_without_gail_is_one_call():
    calls = []

    def episodes(ts, k):
        calls.append(k)
        return ts, {"reward": jnp.zeros((2, k))}

    ts, m = run_blocks(episodes, None, 0, 7, 0)
    assert calls == [7] and m["reward"].shape == (2, 7)


def test_the_gail_round_program_is_the_same_for_ddpg_and_sac_learners():
    """jit_gail_rounds jits the round over (GAIL state, M_e) alone: NETM-DDPG and NETM-SAC of one
    pipeline lower to one program, which JAX's persistent compilation cache then compiles once
    (a lockstep grid's two NETM runs). Over the whole state, as before, the two differed."""
    env_cfg = envs.make_config("static", "osr", "mjx", episode_length=LENGTH, success_window=2)
    env = _TaskEnv(env_cfg)
    texts = {}
    for algo in ("ddpg", "sac"):
        cfg = TrainConfig(
            env=env_cfg,
            agent=AgentConfig(algo=algo, hidden=(8,)),
            replay=ReplayConfig(name="netm", capacity=64, expert_capacity=64),
            gail=GailConfig(
                num_envs=2,
                bc_steps=2,
                prefill=16,
                every=2,
                disc_hidden=(8, 8),
                disc_steps=1,
                batch_size=8,
                generator_capacity=32,
                positive_capacity=64,
            ),
            seeds=2,
            episodes=5,
            warmup_steps=3,
            batch_size=4,
        )
        pipe = gail_pipeline.make(cfg.gail, cfg.agent, env, _fake_demos(3, length=LENGTH), batch_size=cfg.batch_size)
        learner = make_learner(cfg, OBS, pipe)
        ts = jax.eval_shape(jax.vmap(learner.init), jax.random.split(jax.random.PRNGKey(0), 2))
        parts = sharding.jit_chunk(gail_rounds(learner)).lower(gail_parts(ts), 1)
        whole = jax.jit(jax.vmap(lambda t: gail_round(learner, t))).lower(ts)
        texts[algo] = (parts.as_text(), whole.as_text())
    assert texts["ddpg"][0] == texts["sac"][0]
    assert texts["ddpg"][1] != texts["sac"][1]  # the whole state's program is each learner's own
