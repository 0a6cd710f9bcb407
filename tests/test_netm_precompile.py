"""NETM's init (the generator's behaviour cloning) and GAIL round compiled in sibling processes
(netm_jax.precompile) on placeholder demonstrations: the programs the siblings hand back run on
the real demonstrations and give what the programs compiled here give."""

import jax
import numpy as np

from netm_jax import envs, precompile, train
from netm_jax.gail import demos
from netm_jax.gail import pipeline as gail_pipeline
from netm_jax.gail.config import GailConfig
from netm_jax.gail.rounds import gail_rounds_program, jit_gail_rounds, on_state
from netm_jax.learner import make_learner
from netm_jax.replay import ReplayConfig
from test_train import tiny

N = tiny(
    seeds=2,
    replay=ReplayConfig(name="netm", capacity=200, expert_capacity=64),
    gail=GailConfig(
        demo_episodes=9,
        num_envs=2,
        bc_steps=3,
        prefill=16,
        every=2,
        disc_hidden=(8, 8),
        disc_steps=1,
        batch_size=8,
        generator_capacity=32,
        positive_capacity=64,
    ),
)


def _demos(obs_size: int) -> demos.Demos:
    """5 episodes of numbers of their own, as if kept of the 9 the expert would roll (gail.demo_episodes)."""
    rng = np.random.default_rng(4)
    length = N.env.episode_length
    obs = rng.normal(size=(5, length, obs_size)).astype(np.float32)
    act = rng.uniform(-0.05, 0.05, (5, length, 3)).astype(np.float32)
    return demos.Demos(obs, act, np.zeros((5, length), np.float32), obs, {}, N.gail.demo_episodes, 0)


def test_the_siblings_init_and_round_equal_the_ones_compiled_here():
    # Started first: they compile while this process builds the same programs and compiles them itself.
    ahead = {p: precompile.Precompile([N], p, run=0) for p in ("init", "round")}
    try:
        env = envs.from_config(N.env.replace(backend="mjx"))  # the generator's env, as gail.pipeline.for_run builds it
        pipe = gail_pipeline.make(N.gail, N.agent, env, _demos(env.observation_size), N.batch_size)
        lines = []
        want = train.initial_state(N, pipe)
        got = train.initial_state(N, pipe, wrap=precompile.wrapper(ahead["init"], log=lines.append))
        assert lines and lines[0].startswith("precompile (init of run 0): used (") and "compile_s" in lines[0], lines
        assert (
            np.all(np.asarray(want.gail.stats["bc_loss"]) > 0) and want.gail.demos.train_n.tolist() == [4 * 6] * 2
        )  # cloned on the real ones
        jax.tree.map(
            lambda a, b: np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6), got, want
        )
        learner = make_learner(N, N.env.observation_size, pipe)
        here = jit_gail_rounds(learner)
        there = on_state(precompile.wrapper(ahead["round"], log=lines.append)(gail_rounds_program(learner)))
        for _ in range(2):  # the second call too: the loaded program takes the state it gave back
            want, s_want = here(want, 1)
            got, s_got = there(got, 1)
            np.testing.assert_allclose(np.asarray(s_got), np.asarray(s_want))
        assert lines[1].startswith("precompile (round of run 0): used (") and len(lines) == 2, lines
        assert int(got.gail.rounds[0]) == 2 and int(got.replay.pools[0].size.max()) >= 0
        jax.tree.map(
            lambda a, b: np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6), got, want
        )
    finally:
        for a in ahead.values():
            a.close()
