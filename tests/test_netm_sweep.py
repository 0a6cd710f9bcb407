"""NETM in a scenario sweep: each group's pipeline clones, anchors to and judges against its own
scenario's demonstrations (padded to the most the expert could give, the padding never used) and its
generator plays its own scenario; equal to the same group's pipeline made alone. On a pure-jnp
stand-in env (compiles in seconds)."""

import jax
import jax.numpy as jnp
import numpy as np
from test_gail import OBS
from test_gail_schedule import LENGTH, _TaskEnv

from netm_jax import envs
from netm_jax.agents.base import Transition
from netm_jax.agents.config import AgentConfig
from netm_jax.gail import demos as demos_lib
from netm_jax.gail import pipeline as gail_pipeline
from netm_jax.gail.config import GailConfig
from netm_jax.learner import make_learner
from netm_jax.replay import ReplayConfig, ring_buffer
from netm_jax.train_config import TrainConfig


class _FlagEnv(_TaskEnv):
    """The stand-in whose reset shows the scenario flag: dynamic episodes start 1 higher."""

    def reset(self, key, dynamic=None):
        s = super().reset(key)
        return s.replace(obs=s.obs + (0.0 if dynamic is None else jnp.where(dynamic, 1.0, 0.0)))


def _demos(n, seed):
    """n demonstration episodes of numbers of their own (each group's differ)."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, LENGTH, OBS)).astype(np.float32)
    return demos_lib.Demos(
        obs,
        rng.uniform(-0.1, 0.1, (n, LENGTH, 3)).astype(np.float32),
        np.zeros((n, LENGTH), np.float32),
        obs,
        {},
        n,
        seed,
    )


CFG = GailConfig(
    num_envs=2,
    bc_steps=3,
    disc_hidden=(8, 8),
    disc_steps=2,
    batch_size=8,
    generator_capacity=32,
    positive_capacity=64,
    held_out=0.25,
)


def _expert_pool():
    example = Transition(jnp.zeros(OBS), jnp.zeros(3), jnp.zeros(()), jnp.zeros(OBS), jnp.zeros(()))
    return ring_buffer.init(64, example)


def test_a_sweep_group_equals_its_pipeline_made_alone():
    env = _FlagEnv(envs.make_config("static", "osr", "mjx", episode_length=LENGTH, success_window=2))
    d_static, d_dynamic = _demos(8, 0), _demos(4, 1)  # different counts: group 1 is padded
    sweep = gail_pipeline.make(
        CFG, AgentConfig(hidden=(8,)), env, [d_static, d_dynamic], batch_size=4, dynamic=[False, True]
    )
    alone = gail_pipeline.make(CFG, AgentConfig(hidden=(8,)), _Dynamic(env), d_dynamic, batch_size=4)
    key = jax.random.PRNGKey(3)
    gs_sweep, gs_alone = sweep.init(key, 1), alone.init(key)
    assert int(gs_sweep.group) == 1 and int(gs_alone.group) == 0
    assert int(gs_sweep.positives.size) == int(gs_alone.positives.size) == 3 * LENGTH  # 4 episodes, 1 held out
    round_sweep, round_alone = jax.jit(sweep.round), jax.jit(alone.round)
    pool_s, pool_a = _expert_pool(), _expert_pool()
    for _ in range(2):
        gs_sweep, pool_s = round_sweep(gs_sweep, pool_s)
        gs_alone, pool_a = round_alone(gs_alone, pool_a)

    def same(a, b):
        return np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)

    jax.tree.map(same, gs_sweep.replace(group=gs_alone.group, demos=None), gs_alone.replace(demos=None))
    # Its demonstrations: the same transitions, padded to the sweep's larger group (8 episodes, 2 held out).
    ds, da = gs_sweep.demos, gs_alone.demos
    assert ds.train_obs.shape[0] == 6 * LENGTH and da.train_obs.shape[0] == 3 * LENGTH
    for field in ("train", "out"):
        n = int(getattr(da, f"{field}_n"))
        assert int(getattr(ds, f"{field}_n")) == n
        same(getattr(ds, f"{field}_obs")[:n], getattr(da, f"{field}_obs")[:n])
        same(getattr(ds, f"{field}_act")[:n], getattr(da, f"{field}_act")[:n])
    jax.tree.map(same, pool_s, pool_a)
    assert float(gs_sweep.gen_buffer.data.obs[0, 0]) > 0.5  # its generator started in the dynamic scenario's states


class _Dynamic:
    """The same stand-in, always in the dynamic scenario (what a run of that scenario alone plays)."""

    def __init__(self, env):
        self.cfg, self.observation_size, self._env = env.cfg, env.observation_size, env

    def reset(self, key, dynamic=None):
        return self._env.reset(key, True)

    def step(self, state, action):
        return self._env.step(state, action)


def test_the_learner_gives_each_seed_its_groups_pipeline():
    env_cfg = envs.make_config("static", "osr", "mjx", episode_length=LENGTH, success_window=2)
    cfg = TrainConfig(
        env=env_cfg,
        agent=AgentConfig(hidden=(8,)),
        replay=ReplayConfig(name="netm", capacity=64, expert_capacity=64),
        gail=CFG.__class__(**{**CFG.__dict__, "prefill": 16}),
        seeds=4,
        episodes=2,
        scenario_sweep=("static", "dynamic"),
    )
    pipe = gail_pipeline.make(
        cfg.gail, cfg.agent, _FlagEnv(env_cfg), [_demos(8, 0), _demos(4, 1)], batch_size=4, dynamic=[False, True]
    )
    init = make_learner(cfg, OBS, pipe).init
    ts = jax.jit(jax.vmap(init))(jax.random.split(jax.random.PRNGKey(0), 4), jnp.arange(4))
    assert ts.gail.group.tolist() == [0, 0, 1, 1]
    assert ts.gail.positives.size.tolist() == [6 * LENGTH, 6 * LENGTH, 3 * LENGTH, 3 * LENGTH]


def test_make_pipeline_rolls_each_scenarios_demos(monkeypatch):
    rolled, made = [], {}

    def generate_scenarios(env_cfg, scenarios, episodes, seed, env):
        rolled.append((env_cfg.scenario, env.cfg.scenario, tuple(scenarios), seed))
        return {sc: _demos(4, i) for i, sc in enumerate(scenarios)}

    monkeypatch.setattr(demos_lib, "generate_scenarios", generate_scenarios)
    monkeypatch.setattr(
        gail_pipeline, "make", lambda g, a, env, demos, batch, dynamic=None: made.update(demos=demos, dynamic=dynamic)
    )
    env_cfg = envs.make_config("static", "osr", "mjx")
    cfg = TrainConfig(
        env=env_cfg,
        replay=ReplayConfig(name="netm", capacity=100, expert_capacity=100),
        gail=GailConfig(prefill=16),
        seeds=4,
        seed=7,
        scenario_sweep=("static", "dynamic"),
    )
    gail_pipeline.for_run(cfg)
    assert rolled == [("static", "static", ("static", "dynamic"), 7)]  # one rollout program for both scenarios
    assert made["dynamic"] == [False, True] and len(made["demos"]) == 2
    assert not np.array_equal(made["demos"][0].obs, made["demos"][1].obs)  # each group its own scenario's


def test_demos_of_two_scenarios_in_one_program_equal_each_rolled_alone(monkeypatch):
    """demos.generate_scenarios (one vmapped rollout, each episode reset with its scenario's flag)
    against each scenario rolled alone by its own env: the same episodes, the same ones kept."""
    monkeypatch.setattr(demos_lib, "_MEMO", {})
    cfg = envs.make_config("static", "osr", "mjx", episode_length=LENGTH, success_window=2)
    env = _FlagEnv(cfg)
    both = demos_lib.generate_scenarios(cfg, ["static", "dynamic"], 12, 5, env)
    monkeypatch.setattr(demos_lib, "_MEMO", {})
    alone = {
        "static": demos_lib.generate(cfg, 12, 5, env),
        "dynamic": demos_lib.generate(cfg.replace(scenario="dynamic"), 12, 5, _Dynamic(env)),
    }
    for sc in ("static", "dynamic"):
        for f in demos_lib.FIELDS:
            np.testing.assert_allclose(
                getattr(both[sc], f), getattr(alone[sc], f), rtol=1e-6, atol=1e-7, err_msg=f"{sc} {f}"
            )
        assert both[sc].env_config["scenario"] == sc and both[sc].episodes_tried == 12
    assert (
        0 < both["static"].episodes < 12 and both["dynamic"].episodes == 12
    )  # the flag's +1 makes every dynamic one succeed
