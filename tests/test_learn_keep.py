"""The learner call's ``keep`` modes: "always" and "never" compute what "select" computes where its
flag is everywhere true or false (the CPU loop picks them on the host: KeepSchedule)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from netm_jax import train
from netm_jax.cpu_loop import KeepSchedule
from netm_jax.agents.base import Transition
from netm_jax.replay import ReplayConfig
from netm_jax.learner import make_learner
from test_train import tiny


def _learn_twice(cfg, modes):
    """One learner call from the same state and transition in each mode (jitted, not donated)."""
    learner = make_learner(cfg, cfg.env.observation_size, None)
    ts = train.initial_state(cfg, None)
    n = cfg.seeds
    obs = jax.random.normal(jax.random.PRNGKey(3), (n, 1, cfg.env.observation_size))
    tr = Transition(obs, jnp.full((n, 1, 3), 0.1), jnp.ones((n, 1)), obs + 0.5, jnp.zeros((n, 1)))
    keys = jax.random.split(jax.random.PRNGKey(4), n)
    # Two steps: the first fills the replay, the second draws from it.
    out = {}
    for keep in modes:
        call = jax.jit(jax.vmap(lambda ts, tr, k, keep=keep: learner.learn(ts, tr, k, keep)))
        s, _ = call(ts, tr, keys)
        out[keep] = call(s, tr, keys)
    return out


def _assert_same(a, b):
    # Equal to float32 rounding: the two are different programs, bitwise equal at XLA's default
    # optimisation but not at the suite's fast compiles (conftest.py), where one rounds an update's
    # value differently in the last bit. A wrong branch (a kept update dropped, a skipped one
    # applied) differs by far more.
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=1e-9)


def test_always_is_select_past_the_warm_up():
    out = _learn_twice(tiny("cpu", warmup_steps=0, replay=ReplayConfig(capacity=50)), ("select", "always"))
    (ts_s, info_s), (ts_a, info_a) = out["select"], out["always"]
    assert np.all(np.asarray(info_s["updated"]) == 1.0)
    _assert_same(ts_s, ts_a)
    _assert_same(info_s, info_a)


@pytest.mark.parametrize("replay", ["per", "ntm"])
def test_never_is_select_in_the_warm_up(replay):
    # PER: the draw still counts its samples (beta's annealing); NTM: its pools are empty in the first episode.
    warmup = 0 if replay == "ntm" else 100
    out = _learn_twice(
        tiny("cpu", warmup_steps=warmup, replay=ReplayConfig(name=replay, capacity=50)), ("select", "never")
    )
    (ts_s, info_s), (ts_n, info_n) = out["select"], out["never"]
    assert np.all(np.asarray(info_s["updated"]) == 0.0)
    _assert_same(ts_s, ts_n)
    _assert_same(info_s, info_n)
    if replay == "per":
        assert np.all(np.asarray(ts_n.replay.samples) == 2)


def test_the_host_schedule():
    s = KeepSchedule(np.array([0, 0]), warmup_steps=3, n_envs=1)
    assert [s.next() for _ in range(4)] == ["never", "never", "select", "select"]
    s.saw(np.array([0, 5]))  # one agent's replay still empty
    assert s.next() == "select"
    s.saw(np.array([[4, 5]]))
    assert [s.next() for _ in range(2)] == ["always", "always"]
    s = KeepSchedule(np.array([2, 4]), warmup_steps=0, n_envs=1)  # unequal counts: the program decides
    s.saw(np.array([1, 1]))
    assert s.next() == "select"
    s = KeepSchedule(np.array([6]), warmup_steps=10, n_envs=2)  # counted after the step, all envs
    assert [s.next() for _ in range(3)] == ["never", "select", "select"]


@pytest.mark.parametrize("warmup, n_envs, start", [(3, 1, 0), (10, 2, 6), (0, 1, 0), (7, 3, 2)])
def test_a_calls_mode_is_the_one_every_step_of_it_would_get(warmup, n_envs, start):
    # The cpu backend's jitted loop keeps a whole call's updates one way (KeepSchedule.chunk): "never" or
    # "always" only where every step of the call would get that mode from next(), one step at a time.
    for calls in ([1, 1, 1, 1, 1, 1], [2, 3, 1], [4, 4], [9]):
        steps, whole = KeepSchedule(np.array([start]), warmup, n_envs), KeepSchedule(np.array([start]), warmup, n_envs)
        for i, k in enumerate(calls):
            if i == 2:  # the replay seen non-empty from the third call on
                steps.saw(np.array([1])), whole.saw(np.array([1]))
            each = {steps.next() for _ in range(k)}
            assert whole.chunk(k) == (each.pop() if len(each) == 1 and each != {"select"} else "select"), (calls, i)
        assert whole.steps == steps.steps
