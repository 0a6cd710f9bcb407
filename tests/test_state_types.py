"""Every jitted step returns its training state with the avals it was given (shape, dtype and weak
type): a leaf that comes back different makes the next call trace and compile the whole program
again (on the GPU, NTM's chunk compiled twice, about a minute a run, for one weakly typed array).
Checked by tracing only (jax.eval_shape), no compiling."""

import jax
import jax.numpy as jnp
import pytest
from test_gail import OBS, _fake_demos, _PointEnv

from netm_jax import envs
from netm_jax.agents.base import Transition
from netm_jax.agents.config import AgentConfig
from netm_jax.gail import pipeline as gail_pipeline
from netm_jax.gail.config import GailConfig
from netm_jax.gail.rounds import gail_round
from netm_jax.learner import make_learner
from netm_jax.replay import ReplayConfig
from netm_jax.train_config import TrainConfig


def aval(x):
    return x.shape, x.dtype, bool(getattr(x, "weak_type", False))


def changed(before, after):
    """[(path, aval before, aval after)] for every leaf whose aval differs (the trees' structures must match)."""
    assert jax.tree.structure(before) == jax.tree.structure(after)
    flat = jax.tree_util.tree_flatten_with_path(before)[0]
    return [
        (jax.tree_util.keystr(p), aval(b), aval(a))
        for (p, b), a in zip(flat, jax.tree.leaves(after))
        if aval(b) != aval(a)
    ]


@pytest.mark.parametrize("algo", ["sac", "ddpg"])
@pytest.mark.parametrize("replay", ["uniform", "per", "ntm", "netm"])
def test_learner_steps_keep_the_state_avals(algo, replay):
    env_cfg = envs.make_config("static", "osr", "mjx", episode_length=5, success_window=2)
    cfg = TrainConfig(
        env=env_cfg,
        agent=AgentConfig(algo=algo, hidden=(8,)),
        replay=ReplayConfig(name=replay, capacity=64, expert_capacity=64),
        gail=GailConfig(
            num_envs=2, bc_steps=1, prefill=16, disc_hidden=(8, 8), generator_capacity=32, positive_capacity=64
        ),
        seeds=1,
        episodes=2,
        warmup_steps=0,
    )
    pipe = (
        gail_pipeline.make(cfg.gail, cfg.agent, _PointEnv(env_cfg), _fake_demos(3, length=5), batch_size=4)
        if replay == "netm"
        else None
    )
    learner = make_learner(cfg, OBS, pipe)
    ts = jax.eval_shape(learner.init, jax.random.PRNGKey(0))
    tr = Transition(jnp.zeros((1, OBS)), jnp.zeros((1, 3)), jnp.zeros(1), jnp.zeros((1, OBS)), jnp.zeros(1))
    after_learn, _ = jax.eval_shape(learner.learn, ts, tr, jax.random.PRNGKey(1))
    assert changed(ts, after_learn) == []
    final = {k: jnp.zeros(1) for k in ("success", "episode_reward", "accuracy", "safe_rate")}
    infos = {k: jnp.zeros(5) for k in ("updated", "actor_loss", "critic_loss", "temperature")}
    infos.update(nonfinite_reward=jnp.zeros(5, bool), nonfinite_obs=jnp.zeros(5, bool))
    after_end, _ = jax.eval_shape(learner.end_episode, ts, final, infos)
    assert changed(ts, after_end) == []
    if pipe is not None:
        assert changed(ts, jax.eval_shape(lambda t: gail_round(learner, t), ts)) == []
