"""The options of docs/readings.md: each does what its row says, against hand-made cases, and is validated."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from netm_jax import metrics as metrics_lib
from netm_jax.envs import motion
from netm_jax.envs.config import EnvConfig
from netm_jax.replay import ReplayConfig, ntm, ring_buffer
from netm_jax.validation import ConfigError


def test_keep_clear_of_puts_a_cube_back_on_the_sphere_and_mirrors_it():
    centre = jnp.zeros(3)
    pos = jnp.array([[0.1, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.2]])
    vel = jnp.array([[-0.03, 0.04, 0.0], [0.0, -0.05, 0.0], [0.0, 0.0, 0.06]])
    p, v = motion.keep_clear_of(pos, vel, centre, 0.25)
    # Inside and moving in: on the surface, the normal component reversed (-0.03 -> +0.03), the speed kept.
    assert np.allclose(p[0], [0.25, 0.0, 0.0]) and np.allclose(v[0], [0.03, 0.04, 0.0])
    # Outside: untouched.
    assert np.array_equal(p[1], pos[1]) and np.array_equal(v[1], vel[1])
    # Inside but already moving out: back on the surface, the velocity kept.
    assert np.allclose(p[2], [0.0, 0.0, 0.25]) and np.array_equal(v[2], vel[2])
    assert np.allclose(np.linalg.norm(v, axis=-1), np.linalg.norm(vel, axis=-1))


def _episodes(cfg, n=64, steps=100, dynamic=True):
    shoulder, hand = jnp.array([0.0, 0.0, 0.33]), jnp.array([0.3, 0.0, 0.5])

    def one(key):
        m = motion.init_motion(key, cfg, shoulder, hand, dynamic)

        def step(m, _):
            m = motion.advance(m, cfg, cfg.ctrl_dt)
            gap = jnp.linalg.norm(m.obstacle_pos - m.target_pos, axis=-1)
            return m, (gap, jnp.linalg.norm(m.obstacle_vel, axis=-1))

        return jax.lax.scan(step, m, None, steps)[1]

    return jax.jit(jax.vmap(one))(jax.random.split(jax.random.PRNGKey(0), n))


def test_around_layout_keeps_the_target_clear_for_the_whole_episode():
    around = EnvConfig(backend="cpu", obstacle_layout="around")
    gap, speed = (np.asarray(x) for x in _episodes(around))
    # The region's walls win where the sphere crosses them (a target near the region's edge): nearly never.
    assert np.mean(gap >= around.obstacle_clearance - 1e-5) > 0.995
    assert np.allclose(speed, speed[:, :1], rtol=1e-5)  # constant speed through every bounce
    gap_through, _ = (np.asarray(x) for x in _episodes(around.replace(obstacle_layout="through")))
    assert np.mean(gap_through < around.obstacle_clearance) > 0.05  # the other reading lets cubes through


def test_through_layout_is_the_walls_alone():
    cfg = EnvConfig(backend="cpu", obstacle_layout="through")
    m = motion.init_motion(jax.random.PRNGKey(3), cfg, jnp.zeros(3), jnp.array([0.3, 0.0, 0.5]), True)
    m = m.replace(obstacle_pos=m.target_pos[None] + jnp.zeros((3, 3)))  # every cube on the target
    moved = motion.advance(m, cfg, cfg.ctrl_dt)
    assert np.allclose(moved.obstacle_pos, m.obstacle_pos + m.obstacle_vel * cfg.ctrl_dt)


@pytest.mark.parametrize(
    "within, rule, success",
    [
        ([0, 1, 1, 1, 0, 0], "hold", True),  # three in a row mid-episode
        ([0, 1, 1, 1, 0, 0], "hold_to_end", False),  # but not at the end
        ([0, 0, 1, 0, 1, 1], "hold", False),  # never three in a row
        ([0, 0, 0, 1, 1, 1], "hold_to_end", True),
        ([1, 1, 0, 1, 1, 0], "hold", False),
    ],
)
def test_success_rules_by_hand(within, rule, success):
    w = np.array(within)[None]
    s = metrics_lib.episode_summary(w, np.zeros_like(w), np.zeros_like(w, float), window=3, rule=rule)
    assert bool(s["success"][0]) == success
    collided = metrics_lib.episode_summary(w, np.eye(6, dtype=int)[:1], np.zeros_like(w, float), window=3, rule=rule)
    assert not bool(collided["success"][0])  # a collision step fails the episode under either rule


@pytest.mark.parametrize("rule", ["hold", "hold_to_end"])
def test_env_success_follows_the_rule(cpu_env_factory, rule):
    """The CPU env's running counters against the per-step definition, with an arm that reaches the
    target and then leaves it: "hold" succeeds, "hold_to_end" does not."""
    env = cpu_env_factory("static", "osr", dynamics="kinematic", episode_length=20, success_window=3, success_rule=rule)
    s = env.reset(jax.random.PRNGKey(2))
    within, coll = [], []
    for i in range(20):
        t = s.pipeline_state.task
        toward = np.clip(np.asarray(t.motion.target_pos - t.ee_pos), -0.1, 0.1)
        s = env.step(s, toward if i < 16 else np.array([0.0, 0.0, 0.1]))
        within.append(float(s.metrics["within"]))
        coll.append(float(s.metrics["collision"]))
    summary = metrics_lib.episode_summary(np.array(within)[None], np.array(coll)[None], np.zeros((1, 20)), 3, rule)
    assert bool(s.metrics["success"]) == bool(summary["success"][0])
    assert sum(within[:16]) >= 3 and within[-1] == 0.0  # reached, then left
    if sum(coll) == 0:
        assert bool(s.metrics["success"]) == (rule == "hold")


def _ntm_weights(prior, sizes):
    mech, _ = ntm.make(capacity=64, num_envs=1, episode_length=4, expert=True, expert_capacity=64, prior=prior)
    s = mech.init(jnp.zeros(()))
    s = s.replace(pools=tuple(ring_buffer.add(p, jnp.ones(n)) if n else p for p, n in zip(s.pools, sizes)))
    _, _, _, choice = mech.sample(s, jax.random.PRNGKey(0), 20000)
    return np.bincount(np.asarray(choice), minlength=3) / 20000


def test_pool_prior_uniform_starts_at_equal_weights_and_size_at_the_pools_sizes():
    assert np.allclose(_ntm_weights("uniform", (10, 5, 25)), [1 / 3] * 3, atol=0.02)
    assert np.allclose(_ntm_weights("size", (10, 5, 25)), [0.25, 0.125, 0.625], atol=0.02)
    assert np.allclose(_ntm_weights("size", (10, 0, 30)), [0.25, 0.0, 0.75], atol=0.02)  # empty pools stay at 0


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: EnvConfig(obstacle_layout="around_target"), "obstacle_layout"),
        (lambda: EnvConfig(success_rule="last"), "success_rule"),
        (lambda: ReplayConfig(name="ntm", pool_prior="sizes"), "replay.pool_prior"),
        (lambda: ReplayConfig(name="uniform", pool_prior="size"), "replay.pool_prior"),
        (lambda: ReplayConfig(name="netm", pool_prior="size", pool_weights=(1, 1, 1)), "replay.pool_prior"),
    ],
)
def test_bad_reading_options_name_the_field(make, field):
    with pytest.raises(ConfigError, match=field):
        make()
