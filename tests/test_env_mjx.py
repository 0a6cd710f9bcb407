"""The MJX backend against the CPU backend (MuJoCo C), and under jit / vmap / scan."""

import jax
import jax.numpy as jnp
import numpy as np

from netm_jax import envs, expert
from netm_jax.envs.rollout import rollout


def test_mjx_matches_cpu_for_100_steps(mjx_dynamic, cpu_env_factory):
    env, reset, step = mjx_dynamic
    _matches_cpu_for_100_steps(reset, step, cpu_env_factory("dynamic", "gsr"))


def test_chain_fk_kinematic_step_matches_cpu_for_100_steps(cpu_env_factory):
    """fk="chain" in kinematic dynamics: the IK and the step's frames from envs/chain_fk.py, not
    mjx.kinematics; the episode still equals MuJoCo C's (the CPU backend, kinematic too)."""
    env = envs.make("dynamic", "gsr", "mjx", dynamics="kinematic", fk="chain")
    _matches_cpu_for_100_steps(
        jax.jit(env.reset), jax.jit(env.step), cpu_env_factory("dynamic", "gsr", dynamics="kinematic")
    )


def _matches_cpu_for_100_steps(reset, step, cpu):
    key = jax.random.PRNGKey(11)
    actions = np.random.default_rng(0).uniform(-0.1, 0.1, (100, 3))
    s_m, s_c = reset(key), cpu.reset(key)
    assert np.allclose(s_m.obs, s_c.obs, atol=1e-5)
    worst_ee, worst_r = 0.0, 0.0
    for a in actions:
        s_m, s_c = step(s_m, jnp.asarray(a)), cpu.step(s_c, a)
        worst_ee = max(worst_ee, float(np.linalg.norm(s_m.pipeline_state.task.ee_pos - s_c.pipeline_state.task.ee_pos)))
        worst_r = max(worst_r, float(abs(s_m.reward - s_c.reward) / max(abs(float(s_c.reward)), 1.0)))
    assert worst_ee < 1e-3, worst_ee
    assert worst_r < 1e-3, worst_r
    for k in ("accuracy", "safe_rate", "episode_reward"):
        assert np.isclose(s_m.metrics[k], s_c.metrics[k], rtol=1e-3, atol=1e-3), k
    assert float(s_m.done) == float(s_c.done) == 1.0


def _frames_at_own_joints(env, reset, step, n_steps):
    """The largest gap, over a reset and ``n_steps`` steps, between a state's stored frames (what the
    IK's first iteration reads, PandaMjxEnv.current_kinematics) and mjx.kinematics at its joints."""
    fresh = jax.jit(lambda d: env.kinematics(d, d.qpos))
    stored = jax.jit(env.current_kinematics)
    s, worst = reset(jax.random.PRNGKey(3)), 0.0
    for a in [None, *np.random.default_rng(1).uniform(-0.1, 0.1, (n_steps, 3))]:
        s = s if a is None else step(s, jnp.asarray(a))
        d = s.pipeline_state.data
        worst = max(worst, *(float(jnp.max(jnp.abs(x - y))) for x, y in zip(stored(d), fresh(d))))
    return worst


def test_state_frames_are_those_of_its_joints(mjx_dynamic):
    """The IK's first iteration reuses the state's frames instead of a kinematics pass: that is
    only right if every state holds them at its own joints, after a reset (MuJoCo C's rest pose)
    and after steps, in both dynamics."""
    env, reset, step = mjx_dynamic
    assert _frames_at_own_joints(env, reset, step, 3) < 1e-5
    kin = envs.make("static", "osr", "mjx", dynamics="kinematic", episode_length=5, success_window=2)
    assert kin._frames_current
    assert _frames_at_own_joints(kin, jax.jit(kin.reset), jax.jit(kin.step), 3) < 1e-5
    # fk="chain" in kinematic dynamics advances the joints alone (PandaState): its first iteration computes.
    assert not envs.make("static", "osr", "mjx", dynamics="kinematic", fk="chain")._frames_current


def test_nan_action_is_clipped_and_flagged(mjx_dynamic):
    env, reset, step = mjx_dynamic
    s = step(reset(jax.random.PRNGKey(0)), jnp.array([jnp.nan, 0.05, 0.0]))
    assert bool(s.info["invalid_action"])
    assert np.isfinite(np.asarray(s.obs)).all() and np.isfinite(float(s.reward))
    s = step(s, jnp.array([0.0, 0.05, 0.0]))
    assert not bool(s.info["invalid_action"])


def test_vmap_and_scan_rollout_equals_cpu_stepping(cpu_env_factory):
    """rollout() vmaps episodes and scans steps; each episode equals the CPU backend's."""
    kw = dict(dynamics="kinematic", episode_length=10, success_window=3)
    env = envs.make("static", "osr", "mjx", **kw)
    policy = expert.make_policy(env.cfg)
    key = jax.random.PRNGKey(5)
    final, traj = jax.jit(lambda k: rollout(env, policy, k, 2))(key)
    cpu = cpu_env_factory("static", "osr", **kw)
    for i, k in enumerate(jax.random.split(key, 2)):
        s = cpu.reset(k)
        rewards = []
        for _ in range(10):
            s = cpu.step(s, np.asarray(policy(s.obs), np.float64))
            rewards.append(float(s.reward))
        assert np.allclose(traj["reward"][i], rewards, rtol=1e-3, atol=1e-3)
        assert np.isclose(final["accuracy"][i], s.metrics["accuracy"])


def test_brax_training_wrappers_drive_the_env():
    """brax's own wrappers (episode limit, vmap, auto-reset, and the eval wrapper brax's SAC puts
    outside them, which adds its own metric) run the env; auto-reset restores the whole task state
    (cubes, counters), not only the physics."""
    from brax.envs import training

    env = envs.make("static", "osr", "mjx", dynamics="kinematic", episode_length=3, success_window=1)
    wrapped = training.EvalWrapper(training.wrap(env, episode_length=3))
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    step = jax.jit(wrapped.step)
    first_obstacles = np.asarray(state.pipeline_state.task.motion.obstacle_pos)
    for i in range(3):
        state = step(state, jnp.full((2, 3), 0.05))
    assert np.asarray(state.done).tolist() == [1.0, 1.0]
    # After the third step the auto-reset put both envs back to their first state.
    assert np.array_equal(np.asarray(state.pipeline_state.task.step), [0, 0])
    assert np.allclose(np.asarray(state.pipeline_state.task.motion.obstacle_pos), first_obstacles)
