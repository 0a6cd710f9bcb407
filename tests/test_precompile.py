"""netm_jax.precompile: the lockstep program does not read NETM's demonstrations, and NETM's init and
GAIL round take them as padded data, so a sibling process may compile each on placeholders
(tests/test_lockstep.py runs the chunk's whole path, tests/test_netm_precompile.py NETM's)."""

import hashlib
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from netm_jax import lockstep, precompile, sharding, train
from netm_jax.gail import demos
from netm_jax.gail import pipeline as gail_pipeline
from netm_jax.gail.config import GailConfig
from netm_jax.gail.demos import _split, group_demos, padded_episodes
from netm_jax.gail.rounds import gail_parts, gail_rounds
from netm_jax.learner import make_learner
from netm_jax.replay import ReplayConfig
from test_train import tiny

A = tiny(seeds=2)
N = tiny(
    seeds=2,
    replay=ReplayConfig(name="netm", capacity=200, expert_capacity=64),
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
)


def _hash(text: str) -> str:
    return hashlib.sha1(text.encode()).hexdigest()


def _lowered_hashes(env, d):
    """The lowered text's hash of each program a sibling compiles ahead (netm_jax.precompile.build):
    the lockstep chunk of A and N, N's init (behaviour cloning), N's GAIL round."""
    pipe = gail_pipeline.make(N.gail, N.agent, env, d, batch_size=N.batch_size)
    learners = [make_learner(c, env.observation_size, p) for c, p in ((A, None), (N, pipe))]
    init, run = lockstep.make_lockstep([A, N], env=env, learners=learners)
    chunk = lockstep.jit_run(run).lower(precompile.placeholder_shapes(init), 2).as_text()
    jitted_init, args = train.jit_init(N, pipe)
    rounds = sharding.jit_chunk(gail_rounds(learners[1]))
    parts = precompile.placeholder_shapes(lambda: gail_parts(jitted_init(args)))
    return {
        "chunk": _hash(chunk),
        "init": _hash(jitted_init.lower(args).as_text()),
        "round": _hash(rounds.lower(parts, 1).as_text()),
    }


def test_the_programs_are_the_same_whatever_the_demonstrations():
    env = train.make_env(A)
    rng = np.random.default_rng(1)
    length, obs = A.env.episode_length, env.observation_size
    # 5 of 9 rolled episodes kept, against a placeholder of 2 "kept of 9": padded alike, values and counts differ.
    real_like = demos.Demos(
        rng.normal(size=(5, length, obs)).astype(np.float32),
        rng.uniform(-0.1, 0.1, (5, length, 3)).astype(np.float32),
        rng.normal(size=(5, length)).astype(np.float32),
        rng.normal(size=(5, length, obs)).astype(np.float32),
        {},
        9,
        3,
    )
    placeholder = demos.placeholder(A.env, obs, tried=9)
    assert placeholder.obs.shape == (2, length, obs) and not placeholder.obs.any() and placeholder.episodes_tried == 9
    assert _lowered_hashes(env, real_like) == _lowered_hashes(env, placeholder)
    # The padding is to the most the rollout could keep: 9 episodes, 2 held out (gail.held_out 0.2).
    assert padded_episodes(9, 0.2) == (7, 2)
    gd = group_demos([real_like], 0.2)
    assert gd.train_obs.shape == (1, 7 * length, obs) and gd.out_obs.shape == (1, 2 * length, obs)
    assert gd.train_n.tolist() == [4 * length] and gd.out_n.tolist() == [length]  # 5 kept: 4 to train on, 1 held out


def test_padded_episodes_cover_every_count_up_to_the_capacity():
    for held_out in (0.0, 0.2, 0.5, 0.99):
        for cap in (1, 2, 3, 10, 37):
            train_cap, out_cap = padded_episodes(cap, held_out)
            for n in range(1, cap + 1):
                n_train, n_out = _split(n, held_out)
                assert n_train <= train_cap and (n_out or n_train) <= out_cap, (held_out, cap, n)


def test_a_sibling_that_fails_says_why(tmp_path, monkeypatch):
    ahead = precompile.Precompile([A], "chunk", n_episodes=1)
    ahead._proc.kill()  # as a sibling that dies (out of memory, a bug): get() raises with its exit code
    ahead._proc.wait()
    for _ in range(2):  # and again at a later call, not a missing file
        with pytest.raises(RuntimeError, match=r"precompile \(chunk\): the sibling process exited with"):
            ahead.get()


def test_a_failed_sibling_leaves_the_program_to_this_process():
    """initial_state (and jit_gail_rounds alike) given a sibling that died: one line says so, and the
    program compiled here gives the state as without one."""
    ahead = precompile.Precompile([A], "init", run=0)
    ahead._proc.kill()
    ahead._proc.wait()
    lines = []
    got = train.initial_state(A, None, wrap=precompile.wrapper(ahead, log=lines.append))
    assert len(lines) == 1 and lines[0].startswith(
        "precompile (init of run 0): failed, the jitted function compiles instead"
    ), lines
    want = train.initial_state(A, None)
    jax.tree.map(lambda a, b: np.testing.assert_array_equal(np.asarray(a), np.asarray(b)), got, want)


_TWO_DEVICES = """
import os, pathlib, sys
os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
import jax, jax.numpy as jnp
from netm_jax import precompile
assert len(jax.devices()) == 2, jax.devices()
shapes = precompile.placeholder_shapes(lambda: {"x": jnp.zeros(3)})
compiled = jax.jit(lambda s: s["x"] * 2 + 1).lower(shapes).compile()
path = pathlib.Path(sys.argv[1]) / "program.pkl"
precompile.save_program(compiled, shapes, {"compile_s": 0.5}, path)
loaded, loaded_shapes, times = precompile.load_program(path)
assert loaded_shapes == shapes and set(times) == {"compile_s", "load_s"}, (loaded_shapes, times)
print(loaded({"x": jnp.arange(3.0)}).tolist())
"""


def test_a_saved_program_loads_and_runs_on_a_host_of_several_devices(tmp_path):
    # The sibling compiles for the first device; jax's loader defaults to all of them, and on two CPU devices
    # the loaded lockstep program refused its one-device state (a machine of several GPUs alike).
    out = subprocess.run(
        [sys.executable, "-c", _TWO_DEVICES, str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "[1.0, 3.0, 5.0]"
