"""Fuzzing the environments with hypothesis: random and extreme actions, cubes on the target or
inside the arm, singular and limit arm poses. No NaN or inf may reach an observation, a reward or
a metric. The figures (cases tried, failures found and fixed) are in docs/reliability.md."""

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from netm_jax.envs import scene as scene_lib

FINITE32 = st.floats(min_value=-1e30, max_value=1e30, allow_nan=False, allow_infinity=False)
EXTREME = st.sampled_from([0.0, 1e-30, -1e-30, 0.1, -0.1, 1.0, -1.0, 1e3, -1e3, 1e30, -1e30])
ACTION = st.lists(st.one_of(FINITE32, EXTREME), min_size=3, max_size=3)
NON_FINITE_ACTION = st.lists(st.one_of(EXTREME, st.sampled_from([np.nan, np.inf, -np.inf])), min_size=3, max_size=3)


def _limits():
    scene = scene_lib.load_scene()
    return np.asarray(scene.model.jnt_range[:7], np.float64)


LIMITS = _limits()


@st.composite
def arm_pose(draw):
    """A joint configuration: at the limits, all zero (stretched, singular), wrist singular
    (joints 4 and 6 at zero), or uniform inside the limits."""
    kind = draw(st.sampled_from(["zeros", "lower", "upper", "wrist", "mixed_limits", "uniform"]))
    lo, hi = LIMITS[:, 0], LIMITS[:, 1]
    if kind == "zeros":
        q = np.zeros(7)
    elif kind == "lower":
        q = lo.copy()
    elif kind == "upper":
        q = hi.copy()
    else:
        u = np.array(draw(st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7)))
        q = lo + u * (hi - lo)
        if kind == "wrist":
            q[[3, 5]] = np.clip(0.0, lo[[3, 5]], hi[[3, 5]])
        if kind == "mixed_limits":
            pick = np.array(draw(st.lists(st.booleans(), min_size=7, max_size=7)))
            q = np.where(pick, lo, hi)
    return np.clip(q, lo, hi)


@st.composite
def cube_placement(draw):
    """Where the three cubes are: on the target, on the end-effector, at the arm's base, on top
    of each other, or anywhere in a box larger than the workspace."""
    kind = draw(st.sampled_from(["target", "hand", "base", "stacked", "anywhere"]))
    offsets = np.array(draw(st.lists(st.floats(-0.02, 0.02), min_size=9, max_size=9))).reshape(3, 3)
    anywhere = np.array(draw(st.lists(st.floats(-2.0, 2.0), min_size=9, max_size=9))).reshape(3, 3)
    return kind, offsets, anywhere


def _place(kind, offsets, anywhere, target, hand):
    if kind == "target":
        return target[None] + offsets
    if kind == "hand":
        return hand[None] + offsets
    if kind == "base":
        return np.array([0.0, 0.0, 0.1])[None] + offsets
    if kind == "stacked":
        return np.repeat(target[None] + offsets[:1], 3, axis=0)
    return anywhere


@functools.cache
def _jitted_ee(env):
    """The MJX env's end-effector position at joints q, jitted once: eager, mjx.kinematics dispatches op by op,
    about 2 s a call on a 2-core CPU, which was most of the MJX test's time (60 examples)."""
    return jax.jit(lambda d, q: env.kinematics(d, q)[0])


def _assert_finite(state):
    assert np.isfinite(np.asarray(state.obs)).all(), "non-finite observation"
    assert np.isfinite(np.asarray(state.reward)).all(), "non-finite reward"
    for k, v in state.metrics.items():
        assert np.isfinite(np.asarray(v)).all(), f"non-finite metric {k}"


FUZZ = settings(
    max_examples=int(os.environ.get("NETM_FUZZ_EXAMPLES", "60")),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@pytest.mark.parametrize("dynamics", ["physics", "kinematic"])
@FUZZ
@given(
    q=arm_pose(), cubes=cube_placement(), actions=st.lists(ACTION, min_size=1, max_size=4), seed=st.integers(0, 2**16)
)
def test_cpu_env_stays_finite(cpu_env_factory, dynamics, q, cubes, actions, seed):
    env = cpu_env_factory("dynamic", "gsr", dynamics=dynamics)
    s = env.reset(jax.random.PRNGKey(seed))
    ps = s.pipeline_state
    ee, *_ = env.kinematics(q)
    m = ps.task.motion
    obstacles = _place(*cubes, np.asarray(m.target_pos), np.asarray(ee))
    task = ps.task.replace(
        motion=m.replace(obstacle_pos=jnp.asarray(obstacles, jnp.float32)), q_cmd=jnp.asarray(q, jnp.float32)
    )
    s = s.replace(pipeline_state=ps.replace(qpos=q.copy(), ctrl=q.copy(), qvel=np.zeros(7), task=task))
    for a in actions:
        s = env.step(s, np.asarray(a, np.float64))
        _assert_finite(s)


@FUZZ
@given(
    q=arm_pose(),
    cubes=cube_placement(),
    actions=st.lists(st.one_of(ACTION, NON_FINITE_ACTION), min_size=1, max_size=3),
    seed=st.integers(0, 2**16),
)
def test_mjx_env_stays_finite(mjx_dynamic, q, cubes, actions, seed):
    """The MJX env also meets non-finite actions (a diverged policy): it steps them as zero."""
    env, reset, step = mjx_dynamic
    s = reset(jax.random.PRNGKey(seed))
    ps = s.pipeline_state
    d = ps.data.replace(qpos=jnp.asarray(q, jnp.float32), ctrl=jnp.asarray(q, jnp.float32), qvel=jnp.zeros(7))
    m = ps.task.motion
    ee = np.asarray(_jitted_ee(env)(d, jnp.asarray(q, jnp.float32)))
    obstacles = _place(*cubes, np.asarray(m.target_pos), ee)
    task = ps.task.replace(
        motion=m.replace(obstacle_pos=jnp.asarray(obstacles, jnp.float32)), q_cmd=jnp.asarray(q, jnp.float32)
    )
    s = s.replace(pipeline_state=ps.replace(data=d, task=task))
    for a in actions:
        s = step(s, jnp.asarray(a, jnp.float32))
        _assert_finite(s)
