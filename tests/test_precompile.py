"""netm_jax.precompile: the lockstep program does not read NETM's demonstrations, so a sibling
process may compile it on placeholders (tests/test_lockstep.py runs the whole path)."""

import hashlib

import jax
import numpy as np
import pytest

from netm_jax import demos, gail_pipeline, lockstep, precompile, train
from netm_jax.gail_pipeline import GailConfig
from netm_jax.replay import ReplayConfig
from netm_jax.validation import ConfigError
from test_train import tiny

A = tiny(seeds=2)
N = tiny(seeds=2, replay=ReplayConfig(name="netm", capacity=200, expert_capacity=64),
         gail=GailConfig(num_envs=2, bc_steps=2, prefill=16, every=2, disc_hidden=(8, 8), disc_steps=1, batch_size=8,
                         generator_capacity=32, positive_capacity=64))  # fmt: skip


def _lowered_hash(env, d):
    pipe = gail_pipeline.make(N.gail, N.agent, env, d, batch_size=N.batch_size)
    learners = [train.make_learner(c, env.observation_size, p) for c, p in ((A, None), (N, pipe))]
    init, run = lockstep.make_lockstep([A, N], env=env, learners=learners)
    text = jax.jit(run, static_argnums=1, donate_argnums=0).lower(precompile.placeholder_shapes(init), 2).as_text()
    return hashlib.sha1(text.encode()).hexdigest()


def test_the_program_is_the_same_whatever_the_demonstrations():
    env = train.make_env(A)
    rng = np.random.default_rng(1)
    length, obs = A.env.episode_length, env.observation_size
    real_like = demos.Demos(rng.normal(size=(5, length, obs)).astype(np.float32), rng.uniform(-0.1, 0.1, (5, length, 3)).astype(np.float32),
                            rng.normal(size=(5, length)).astype(np.float32), rng.normal(size=(5, length, obs)).astype(np.float32), {}, 9, 3)  # fmt: skip
    placeholder = demos.placeholder(A.env, obs)
    assert placeholder.obs.shape == (2, length, obs) and not placeholder.obs.any()
    assert _lowered_hash(env, real_like) == _lowered_hash(env, placeholder)


def test_precompile_and_compile_ahead_are_exclusive(tmp_path):
    from netm_jax import runner

    with pytest.raises(ConfigError, match="choose one"):
        runner.train_lockstep([A], [str(tmp_path / "a")], [False], compile_ahead=True, precompile=True)


def test_a_sibling_that_fails_says_why(tmp_path, monkeypatch):
    ahead = precompile.Precompile([A], 1)
    ahead._proc.kill()  # as a sibling that dies (out of memory, a bug): get() raises with its exit code
    ahead._proc.wait()
    for _ in range(2):  # and again at a later call, not a missing file
        with pytest.raises(RuntimeError, match="precompile: the sibling process exited with"):
            ahead.get()
