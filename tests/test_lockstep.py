"""Runs in one program (netm_jax.lockstep): each run's agents train as in a program of their own."""

import jax
import numpy as np
import pytest

from netm_jax import envs, lockstep, sharding
from netm_jax.agents.config import AgentConfig
from netm_jax.replay import ReplayConfig
from netm_jax.runner import initial_state
from netm_jax.train import make_episodes
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError


def tiny(**kw):  # test_train's tiny run
    env = envs.make_config("static", "osr", "mjx", dynamics="kinematic", episode_length=6, success_window=2)
    base = dict(env=env, agent=AgentConfig(algo="sac", hidden=(16,)), replay=ReplayConfig(capacity=200), episodes=3, seeds=2,
                batch_size=8, warmup_steps=8, chunk_episodes=2)  # fmt: skip
    return TrainConfig(**{**base, **kw})


# Two runs that differ in everything but the environment: algorithm, replay mechanism, seeds, and
# the second sweeps both scenarios (its agents' resets take their group's scenario).
A = tiny(seeds=2)
B = tiny(agent=AgentConfig(algo="ddpg", hidden=(16,)), replay=ReplayConfig(name="per", capacity=200), seeds=4,
         scenario_sweep=("static", "dynamic"))  # fmt: skip
EPISODES = 2


@pytest.fixture(scope="module")
def runs():
    init, run = lockstep.make_lockstep([A, B])
    together = jax.jit(run, static_argnums=1)(init(), EPISODES)
    # B alone (each MJX compile costs 30-60 s on CI's CPU): B's agents sit after A's in the shared
    # batch, so a slicing or key mix-up between the runs shows here.
    _, run_b = make_episodes(B)
    return together, {1: sharding.jit_chunk(run_b)(initial_state(B), EPISODES)}


def test_each_run_trains_as_in_a_program_of_its_own(runs):
    (tss, ms), alone = runs
    assert ms[0]["accuracy"].shape == (A.seeds, EPISODES) and ms[1]["accuracy"].shape == (B.seeds, EPISODES)
    for i, (ts_alone, m_alone) in alone.items():
        for k in ("reward", "accuracy", "safe_rate", "critic_loss", "actor_loss", "updates"):
            np.testing.assert_allclose(ms[i][k], m_alone[k], rtol=1e-4, atol=1e-5, err_msg=f"run {i} {k}")
        for a, b in zip(jax.tree.leaves(tss[i].agent), jax.tree.leaves(ts_alone.agent)):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)
        assert (tss[i].env_steps == ts_alone.env_steps).all() and (tss[i].key == ts_alone.key).all()
    assert ms[0]["updates"].sum() > 0 and ms[1]["updates"].sum() > 0  # both learned, not only stepped


def test_runs_that_do_not_share_an_environment_are_refused():
    with pytest.raises(ConfigError, match="env.episode_length"):
        lockstep.make_lockstep([A, tiny(env=A.env.replace(episode_length=7))])
    with pytest.raises(ConfigError, match="num_envs=2"):
        lockstep.make_lockstep([A, tiny(num_envs=2)])
    with pytest.raises(ConfigError, match="at least one config"):
        lockstep.make_lockstep([])


def test_train_lockstep_writes_each_runs_folder_and_resumes(runs, tmp_path):
    """The host loop: one folder per run, metrics as the program's, cut after one episode and resumed."""
    from netm_jax import logger, runner

    (_, ms), _ = runs
    cfgs = [c.replace(chunk_episodes=1, checkpoint_every=1) for c in (A, B)]
    outs = [str(tmp_path / "a"), str(tmp_path / "b")]
    summaries = runner.train_lockstep(cfgs, outs, [False, False], progress=False, stop_after=1)
    assert [s["episodes"] for s in summaries] == [1, 1] and all(s["interrupted"] is False for s in summaries)
    (tmp_path / "a" / "summary.json").unlink()  # as the grid sees a cut run: no summary
    summaries = runner.train_lockstep([None, None], outs, [True, True], progress=False)
    assert [s["episodes"] for s in summaries] == [3, 3] and summaries[0]["wall_s_earlier"] > 0
    for i, out in enumerate(outs):
        m = logger.read_metrics(out)
        for k in ("reward", "accuracy", "critic_loss", "actor_loss"):  # the episodes the fixture ran
            np.testing.assert_allclose(m[k][:, :EPISODES], ms[i][k], rtol=1e-4, atol=1e-5, err_msg=f"run {i} {k}")
    with pytest.raises(ConfigError, match="episodes differ"):
        runner.train_lockstep([A, B.replace(episodes=4)], [str(tmp_path / "c"), str(tmp_path / "d")], [False, False], progress=False)
