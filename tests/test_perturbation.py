"""Sensor noise, actuation delay, execution noise and the cube count (envs/perturbation.py): each changes
what it should and nothing else, both backends agree, and with all of them off the environment is the
one recorded in tests/data/default_env_rollouts.json."""

import json
import os
import pathlib

import jax
import mujoco
import numpy as np
import pytest

from netm_jax import config_io, envs, evaluate, expert, host_loop
from netm_jax.agents.config import AgentConfig
from netm_jax.envs import perturbation, task
from netm_jax.envs.config import EnvConfig
from netm_jax.replay import ReplayConfig
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError

GOLDEN = pathlib.Path(__file__).parent / "data" / "default_env_rollouts.json"
STEPS = 8


def _actions(n=STEPS, scale=0.1):
    return np.asarray(jax.random.uniform(jax.random.PRNGKey(8), (n, 3), minval=-scale, maxval=scale), np.float64)


def _roll(env, actions, key=7):
    states = [env.reset(jax.random.PRNGKey(key))]
    for a in actions:
        states.append(env.step(states[-1], a))
    return states


@pytest.fixture(scope="module")
def make():
    cache = {}

    def get(**kw):
        key = tuple(sorted(kw.items()))
        if key not in cache:
            cache[key] = envs.from_config(envs.make_config("dynamic", "osr", "cpu", dynamics="kinematic", **kw))
        return cache[key]

    return get


@pytest.fixture(scope="module")
def base(make):
    return _roll(make(), _actions())


def _parts(obs, n_cubes=3):
    """The observation's 3-vectors: arm pos, arm vel, target rel pos, target rel vel, cubes' rel pos, rel vel."""
    return np.asarray(obs).reshape(4 + 2 * n_cubes, 3)


def test_off_by_default_is_the_recorded_environment():
    """Every backend path the perturbations touch, with them off, gives the rollouts recorded before they
    existed: bitwise with the jax and the XLA flags (the suite's, conftest.py) that recorded them, to float
    rounding with others."""
    golden = json.loads(GOLDEN.read_text())
    exact = jax.__version__ == golden["jax"] and os.environ.get("XLA_FLAGS") == golden["xla_flags"]
    assert not EnvConfig().perturbed
    for name, case in golden["cases"].items():
        scenario, dynamics = name.split("-")
        env = envs.from_config(envs.make_config(scenario, "osr", "cpu", dynamics=dynamics))
        states = _roll(env, np.asarray(jax.random.uniform(jax.random.PRNGKey(8), (15, 3), minval=-0.1, maxval=0.1)))
        assert states[-1].pipeline_state.task.perturbation is None and "executed_action" not in states[-1].info
        obs = np.asarray([np.asarray(s.obs) for s in states])
        rew = np.asarray([float(s.reward) for s in states[1:]])
        if exact:
            assert obs.tolist() == case["obs"] and rew.tolist() == case["reward"], name
        else:
            np.testing.assert_allclose(obs, case["obs"], atol=1e-5, err_msg=name)
            np.testing.assert_allclose(rew, case["reward"], atol=1e-5, err_msg=name)


@pytest.mark.parametrize(
    "sensor, changed",
    [("arm", "all"), ("target", (2, 3)), ("cubes", tuple(range(4, 10)))],
)
def test_sensor_noise_changes_its_measurements_and_nothing_else(make, base, sensor, changed):
    env = make(**{f"noise_{sensor}": (0.01, 0.05)})
    states = _roll(env, _actions())
    for s, b in zip(states, base):
        t, tb = s.pipeline_state.task, b.pipeline_state.task
        # The true state, the reward and the metrics are the unperturbed episode's.
        np.testing.assert_array_equal(t.ee_pos, tb.ee_pos)
        np.testing.assert_array_equal(t.motion.obstacle_pos, tb.motion.obstacle_pos)
        assert float(s.reward) == float(b.reward) and float(s.metrics["accuracy"]) == float(b.metrics["accuracy"])
        diff = _parts(s.obs) - _parts(b.obs)
        # Parts without noise agree to float rounding (the perturbed step is another compiled program).
        moved = np.abs(diff).max(axis=1) > 1e-5
        assert np.abs(diff[~moved]).max(initial=0.0) < 1e-6
        if changed == "all":
            # The arm's error enters every relative part with the opposite sign (a difference of measurements),
            # except where the target's or a cube's own error is zero: then it is exactly minus the arm's.
            assert moved.all()
            np.testing.assert_allclose(diff[2], -diff[0], atol=1e-6)
            np.testing.assert_allclose(diff[4:7], -np.broadcast_to(diff[0], (3, 3)), atol=1e-6)
            np.testing.assert_allclose(diff[7:10], -np.broadcast_to(diff[1], (3, 3)), atol=1e-6)
        else:
            assert set(np.flatnonzero(moved)) == set(changed)


def test_sensor_noise_has_its_standard_deviation():
    cfg = envs.make_config("dynamic", "osr", "cpu", noise_arm=(0.01, 0.1), noise_target=(0.02, 0.0), n_obstacles=5)
    p = perturbation.init(cfg, jax.random.PRNGKey(0))

    def draws(p, _):
        p, noise = perturbation.sensor_noise(cfg, p)
        return p, noise

    _, noise = jax.lax.scan(draws, p, None, length=4000)
    assert noise["cube_pos"].shape == (4000, 5, 3)
    for name, want in [("arm_pos", 0.01), ("arm_vel", 0.1), ("target_pos", 0.02), ("target_vel", 0.0)]:
        np.testing.assert_allclose(np.std(noise[name]), want, rtol=0.05, err_msg=name)
    assert np.all(noise["cube_pos"] == 0) and np.all(noise["cube_vel"] == 0)
    assert abs(float(np.corrcoef(noise["arm_pos"][:-1, 0], noise["arm_pos"][1:, 0])[0, 1])) < 0.05  # white


@pytest.mark.parametrize("k", [1, 3])
def test_a_delay_executes_each_action_k_steps_later(make, k):
    actions = _actions()
    delayed = _roll(make(action_delay=k), actions)
    shifted = _roll(make(), np.concatenate([np.zeros((k, 3)), actions[:-k]]))
    for s, b in zip(delayed, shifted):
        np.testing.assert_array_equal(s.pipeline_state.task.ee_pos, b.pipeline_state.task.ee_pos)
        np.testing.assert_array_equal(s.obs, b.obs)
    executed = np.asarray([s.info["executed_action"] for s in delayed[1:]])
    np.testing.assert_array_equal(executed[:k], 0.0)
    np.testing.assert_allclose(executed[k:], actions[:-k], atol=1e-7)


def test_execution_noise_moves_the_arm_as_the_noisy_action_would(make):
    actions = _actions(scale=0.05)  # inside the action box with the noise added: no clipping on either side
    noisy = _roll(make(action_noise=0.005), actions)
    executed = np.asarray([s.info["executed_action"] for s in noisy[1:]], np.float64)
    error = executed - actions
    assert np.all(np.abs(error) > 0) and np.all(np.abs(error) < 0.03)
    clean = _roll(make(), executed)
    for s, b in zip(noisy, clean):
        np.testing.assert_array_equal(s.pipeline_state.task.ee_pos, b.pipeline_state.task.ee_pos)
        np.testing.assert_array_equal(s.obs, b.obs)


def test_randomised_sizes_are_drawn_per_episode_from_zero_to_the_configured():
    cfg = envs.make_config(
        "dynamic", "osr", "cpu", noise_arm=(0.02, 0.1), action_noise=0.01, action_delay=3, randomise_perturbations=True
    )
    ps = jax.vmap(lambda k: perturbation.init(cfg, k))(jax.random.split(jax.random.PRNGKey(0), 400))
    assert set(np.asarray(ps.delay).tolist()) == {0, 1, 2, 3}
    arm = np.asarray(ps.noise[:, 0])
    assert np.all(arm >= 0) and np.all(arm[:, 0] <= 0.02) and np.all(arm[:, 1] <= 0.1)
    np.testing.assert_allclose(arm.mean(axis=0), [0.01, 0.05], rtol=0.1)  # uniform from 0
    assert np.all(np.asarray(ps.noise[:, 1:]) == 0)  # sizes that are zero stay zero
    assert 0 <= float(ps.action_noise.min()) and float(ps.action_noise.max()) <= 0.01
    fixed = perturbation.init(cfg.replace(randomise_perturbations=False), jax.random.PRNGKey(1))
    assert int(fixed.delay) == 3 and float(fixed.action_noise) == pytest.approx(0.01)


@pytest.mark.parametrize("n", [1, 5])
def test_the_cube_count_sets_the_scene_the_distances_and_the_observation(make, n):
    env = make(n_obstacles=n)
    assert env.observation_size == 12 + 6 * n and len(env.cfg.observation_layout) == 4 + 2 * n
    states = _roll(env, _actions())
    m, d = env.model, env.data
    sc = env.scene
    assert len(sc.obstacle_mocap) == n and len(sc.box_geoms) == n + 1
    caps = sc.capsule_geoms
    for s in states[1:]:
        t = s.pipeline_state.task
        assert t.motion.obstacle_pos.shape == (n, 3)
        d.qpos[:] = s.pipeline_state.qpos
        d.mocap_pos[sc.obstacle_mocap] = t.motion.obstacle_pos
        mujoco.mj_kinematics(m, d)
        ours = task.arm_distances(env.consts, t.motion, d.geom_xpos[caps], d.geom_xmat[caps].reshape(-1, 3, 3))
        ref = [[mujoco.mj_geomDistance(m, d, int(g), int(b), 2.0, None) for b in sc.box_geoms] for g in caps]
        np.testing.assert_allclose(np.asarray(ours)[:, :n], np.asarray(ref)[:, :n], atol=1e-3)
        assert float(s.info["min_distance"]) == pytest.approx(
            float(np.min(np.asarray(ours)[np.asarray(sc.pair_mask)])), abs=1e-5
        )
        # Cubes nearest first: the observation's relative cube positions are the motion's, reordered.
        rel = _parts(s.obs, n)[4 : 4 + n] + np.asarray(t.ee_pos)
        np.testing.assert_allclose(np.sort(rel, axis=0), np.sort(np.asarray(t.motion.obstacle_pos), axis=0), atol=1e-5)
    # The expert reads every observed cube.
    assert expert.make_policy(env.cfg)(states[-1].obs).shape == (3,)


def test_a_policy_of_three_cubes_meets_five_with_the_same_layout(make):
    cfg = make(n_obstacles=5, observed_obstacles=3).cfg
    assert cfg.observation_size == EnvConfig().observation_size
    assert cfg.observation_layout == EnvConfig().observation_layout


def test_backends_agree_under_every_perturbation():
    kw = dict(
        action_delay=2,
        action_noise=0.01,
        noise_arm=(0.01, 0.02),
        noise_target=(0.01, 0.01),
        noise_cubes=(0.02, 0.02),
        n_obstacles=4,
        randomise_perturbations=True,
    )
    actions = _actions().astype(np.float32)
    obs = {}
    for backend, extra in (("cpu", {}), ("mjx", {"fk": "chain"})):
        env = envs.from_config(envs.make_config("dynamic", "osr", backend, dynamics="kinematic", **kw, **extra))
        reset, step = (env.reset, env.step) if backend == "cpu" else (jax.jit(env.reset), jax.jit(env.step))
        states = [reset(jax.random.PRNGKey(7))]
        for a in actions:
            states.append(step(states[-1], a))
        obs[backend] = np.asarray([np.asarray(s.obs) for s in states])
    np.testing.assert_allclose(obs["cpu"], obs["mjx"], atol=2e-5)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"n_obstacles": 6}, "n_obstacles=6 is out of range: allowed in [1, 5]"),
        ({"noise_arm": (-0.01, 0.0)}, "noise_arm[0]=-0.01 is out of range"),
        ({"noise_cubes": (0.01,)}, "noise_cubes=(0.01,) must be two numbers"),
        ({"action_delay": 1.5}, "action_delay=1.5 must be an integer"),
        ({"observed_obstacles": 4}, "observed_obstacles=4 is out of range: allowed in [1, 3]"),
        ({"obstacle_obs": "nearest", "observed_obstacles": 2}, "contradicts obstacle_obs='nearest'"),
        ({"randomise_perturbations": "yes"}, "randomise_perturbations='yes' must be true or false"),
    ],
)
def test_bad_perturbations_are_refused_in_one_line(kw, message):
    with pytest.raises(ConfigError) as err:
        EnvConfig(**kw)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_run_trains_and_evaluates_with_randomised_perturbations_and_five_cubes(tmp_path):
    """Domain randomisation end to end: the CPU backend's jitted loop (the callback env, as MJX's lockstep step
    runs the same task functions), its config written and read back, its actors evaluated in another scene."""
    env = envs.make_config(
        "dynamic",
        "osr",
        "cpu",
        dynamics="kinematic",
        episode_length=6,
        success_window=2,
        n_obstacles=5,
        observed_obstacles=3,
        action_delay=2,
        noise_arm=(0.01, 0.05),
        noise_cubes=(0.02, 0.0),
        action_noise=0.01,
        randomise_perturbations=True,
    )
    cfg = TrainConfig(
        env=env,
        agent=AgentConfig(hidden=(16,)),
        replay=ReplayConfig(name="ntm"),
        episodes=2,
        seeds=2,
        batch_size=8,
        warmup_steps=6,
        chunk_episodes=1,
        cpu_loop="jit",
    )
    host_loop.train(cfg, str(tmp_path / "run"), progress=False)
    assert config_io.read_run_config(tmp_path / "run") == cfg
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 4 and all(np.isfinite(r["reward"]) and r["nonfinite_obs"] == 0 for r in rows)
    out = evaluate.evaluate(str(tmp_path / "run"), 1, sets=["env.n_obstacles=4", "env.action_delay=0"])
    assert len(out["accuracy"]["per_seed"]) == 2 and 0 <= out["expert"]["safe_rate"]["mean"] <= 1
