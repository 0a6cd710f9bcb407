"""The environment on the CPU backend: IK, motion, metrics, determinism, bad actions."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from netm_jax import envs
from netm_jax import metrics as metrics_lib
from netm_jax.envs import ik, motion


def _run(env, key, actions):
    s = env.reset(key)
    out = [s]
    for a in actions:
        s = env.step(s, a)
        out.append(s)
    return out


def test_hinge_jacobian_equals_mj_jac_site(cpu_env_factory):
    env = cpu_env_factory("static", "osr")
    m, d = env.model, mujoco.MjData(env.model)
    rng = np.random.default_rng(0)
    for _ in range(5):
        d.qpos[:] = rng.uniform(env.scene.joint_low, env.scene.joint_high)
        mujoco.mj_forward(m, d)
        jp, jr = np.zeros((3, 7)), np.zeros((3, 7))
        mujoco.mj_jacSite(m, d, jp, jr, env.scene.ee_site)
        ours_p, ours_r = ik.hinge_jacobian(d.xaxis, d.xanchor, d.site_xpos[env.scene.ee_site])
        assert np.allclose(ours_p, jp, atol=1e-6) and np.allclose(ours_r, jr, atol=1e-6)


def test_inverse3_equals_numpy_on_the_iks_matrices(cpu_env_factory):
    """The IK's 3 x 3 inverse (adjugate) against numpy's, on J J^T + lambda^2 I at random joints."""
    env = cpu_env_factory("static", "osr")
    m, d, site = env.model, mujoco.MjData(env.model), env.scene.ee_site
    rng = np.random.default_rng(3)
    mats = []
    for q in rng.uniform(env.scene.joint_low, env.scene.joint_high, size=(64, 7)):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        jacp = np.zeros((3, 7))
        mujoco.mj_jacSite(m, d, jacp, None, site)
        mats.append(jacp @ jacp.T + env.cfg.ik_damping**2 * np.eye(3))
    mats = np.array(mats)
    got = np.asarray(ik.inverse3(jnp.asarray(mats, jnp.float32)))
    want = np.linalg.inv(mats)
    assert np.max(np.abs(got - want) / np.max(np.abs(want), axis=(1, 2), keepdims=True)) < 1e-4


def test_ik_reaches_reachable_targets_within_5mm(cpu_env_factory):
    """Kinematic model: from the current pose, any displacement in the action box is reached."""
    env = cpu_env_factory("static", "osr", dynamics="kinematic")
    rng = np.random.default_rng(3)
    s = env.reset(jax.random.PRNGKey(0))
    errors = []
    for _ in range(40):
        ee = np.asarray(s.pipeline_state.task.ee_pos)
        target = np.clip(ee + rng.uniform(-0.1, 0.1, 3), env.cfg.target_low, env.cfg.target_high)
        s = env.step(s, target - ee)
        errors.append(np.linalg.norm(np.asarray(s.pipeline_state.task.ee_pos) - target))
    assert max(errors) < 5e-3, max(errors)


def test_servos_track_in_physics_mode(cpu_env_factory):
    """Position servos: the hand ends each 0.05 s step near the IK target (the action's goal)."""
    env = cpu_env_factory("static", "osr")
    s = env.reset(jax.random.PRNGKey(0))
    lag = []
    for i in range(30):
        ee = np.asarray(s.pipeline_state.task.ee_pos)
        a = np.array([0.0, 0.03, -0.02]) * (1 if (i // 5) % 2 == 0 else -1)  # stay inside the workspace
        s = env.step(s, a)
        lag.append(np.linalg.norm(np.asarray(s.pipeline_state.task.ee_pos) - (ee + a)))
    # A 3.6 cm step is followed to within 7 mm in one step, and no error builds up.
    assert max(lag) < 7e-3, lag


def test_same_key_same_episode_and_keys_differ(cpu_env_factory):
    env = cpu_env_factory()
    acts = [np.array([0.05, -0.02, 0.01])] * 5
    a = _run(env, jax.random.PRNGKey(7), acts)
    b = _run(env, jax.random.PRNGKey(7), acts)
    c = _run(env, jax.random.PRNGKey(8), acts)
    for x, y in zip(a, b):
        assert np.array_equal(x.obs, y.obs) and x.reward == y.reward
    assert not np.allclose(a[0].obs, c[0].obs)


def test_obstacles_stay_in_their_region():
    from netm_jax import envs

    cfg = envs.make_config("dynamic")
    c_shoulder, c_hand = jnp.array([0.0, 0.0, 0.333]), jnp.array([0.3, 0.0, 0.49])

    @jax.jit
    def trajectory(key):
        m0 = motion.init_motion(key, cfg, c_shoulder, c_hand)
        return jax.lax.scan(lambda m, _: (motion.advance(m, cfg, 0.05),) * 2, m0, None, length=2000)[1]

    lo, hi = np.asarray(cfg.obstacle_low), np.asarray(cfg.obstacle_high)
    t_lo, t_hi = np.asarray(cfg.target_low), np.asarray(cfg.target_high)
    for seed in range(10):
        traj = trajectory(jax.random.PRNGKey(seed))
        pos = np.asarray(traj.obstacle_pos)
        assert (pos >= lo - 1e-6).all() and (pos <= hi + 1e-6).all()
        speed = np.linalg.norm(np.asarray(traj.obstacle_vel), axis=-1)
        assert np.allclose(speed, speed[0], rtol=1e-5)  # constant speed through bounces
        tp = np.asarray(jax.vmap(lambda m: m.target_pos)(traj))
        assert (tp >= t_lo - 1e-6).all() and (tp <= t_hi + 1e-6).all()
        assert np.ptp(tp, axis=0).max() > 0.01  # the dynamic target really moves


def test_static_target_stands_still(cpu_env_factory):
    env = cpu_env_factory("static", "osr")
    states = _run(env, jax.random.PRNGKey(1), [np.zeros(3)] * 5)
    targets = [np.asarray(s.pipeline_state.task.motion.target_pos) for s in states]
    assert all(np.array_equal(t, targets[0]) for t in targets)


def test_episode_counters_match_metrics_definitions(cpu_env_factory):
    env = cpu_env_factory("static", "osr", dynamics="kinematic", episode_length=20, success_window=5)
    s = env.reset(jax.random.PRNGKey(2))
    within, coll, rew = [], [], []
    for _ in range(20):
        t = s.pipeline_state.task
        s = env.step(s, np.clip(np.asarray(t.motion.target_pos - t.ee_pos), -0.1, 0.1))
        within.append(float(s.metrics["within"]))
        coll.append(float(s.metrics["collision"]))
        rew.append(float(s.reward))
    summary = metrics_lib.episode_summary(np.array(within)[None], np.array(coll)[None], np.array(rew)[None], window=5)
    assert float(s.done) == 1.0
    assert np.isclose(s.metrics["accuracy"], summary["accuracy"][0])
    assert np.isclose(s.metrics["safe_rate"], summary["safe_rate"][0])
    assert np.isclose(s.metrics["episode_reward"], summary["reward"][0], rtol=1e-5)
    assert bool(s.metrics["success"]) == bool(summary["success"][0])
    assert sum(within) > 5  # the chase reached the target


def test_success_definition():
    assert bool(metrics_lib.is_success(10, 0))
    assert not bool(metrics_lib.is_success(9, 0))
    assert not bool(metrics_lib.is_success(50, 1))


def test_observation_layout(cpu_env_factory):
    env = cpu_env_factory()
    s = env.reset(jax.random.PRNGKey(4))
    t = s.pipeline_state.task
    obs = np.asarray(s.obs)
    assert obs.shape == (30,)
    assert np.allclose(obs[:3], t.ee_pos) and np.allclose(obs[6:9], t.motion.target_pos - t.ee_pos)
    # Cubes are listed nearest to the arm first.
    rel = obs[12:21].reshape(3, 3) + np.asarray(t.ee_pos)
    assert sorted(map(tuple, np.round(rel, 5))) == sorted(map(tuple, np.round(np.asarray(t.motion.obstacle_pos), 5)))
    nearest = cpu_env_factory(obstacle_obs="nearest").reset(jax.random.PRNGKey(4))
    assert nearest.obs.shape == (18,)
    assert np.allclose(nearest.obs, np.concatenate([obs[:15], obs[21:24]]))


@pytest.mark.parametrize("action, message", [(np.zeros(4), r"shape \(3,\)"), (np.array([np.nan, 0, 0]), "finite")])
def test_bad_actions_are_rejected(cpu_env_factory, action, message):
    env = cpu_env_factory()
    s = env.reset(jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=message):
        env.step(s, action)


def test_out_of_box_actions_are_clipped(cpu_env_factory):
    env = cpu_env_factory("static", "osr", dynamics="kinematic")
    s0 = env.reset(jax.random.PRNGKey(0))
    big = env.step(s0, np.array([5.0, 0.0, 0.0]))
    ok = env.step(s0, np.array([0.1, 0.0, 0.0]))
    assert np.allclose(big.obs, ok.obs)


def test_a_traced_scenario_flag_gives_each_scenarios_episode():
    """motion.init_motion's ``dynamic`` flag (traced under vmap, for agents of both scenarios in
    one program) gives, key for key, the static and the dynamic scenario's own initial motion (to
    float rounding: vmapped and jitted against eager)."""
    static, dynamic = envs.make_config("static", "osr", "cpu"), envs.make_config("dynamic", "osr", "cpu")
    shoulder, hand = jnp.array([0.0, 0.0, 0.33]), jnp.array([0.3, 0.0, 0.5])
    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    flags = jnp.array([False, True, False, True])
    mixed = jax.jit(jax.vmap(lambda k, f: motion.init_motion(k, static, shoulder, hand, f)))(keys, flags)
    for i, cfg in enumerate((static, dynamic, static, dynamic)):
        own = motion.init_motion(keys[i], cfg, shoulder, hand)
        for a, b in zip(jax.tree.leaves(own), jax.tree.leaves(jax.tree.map(lambda x: x[i], mixed))):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-8)
    assert float(jnp.abs(mixed.target_amp[1]).sum()) > 0 and float(jnp.abs(mixed.target_amp[0]).sum()) == 0


def test_step_many_equals_stepping_each_state_alone(cpu_env_factory):
    # The training loop steps its agents as one batch (cpu_loop.run_host); Gym and evaluation step one state at a time.
    from netm_jax.envs.cpu_env import stack_states

    env = cpu_env_factory("dynamic", "gsr")
    states = [env.reset(jax.random.PRNGKey(k), dynamic=k != 1) for k in range(3)]
    batch = stack_states(states)
    rng = np.random.default_rng(0)
    for _ in range(4):
        actions = rng.uniform(-0.08, 0.08, (3, 3))
        batch = env.step_many(batch, actions)
        states = [env.step(s, a) for s, a in zip(states, actions)]
    alone = stack_states(states)
    for a, b in zip(jax.tree.leaves(batch), jax.tree.leaves(alone)):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    assert not np.allclose(batch.obs[0], batch.obs[1])  # the states differ
    with pytest.raises(ValueError, match=r"actions must have shape \(3, 3\)"):
        env.step_many(batch, np.zeros((2, 3)))
