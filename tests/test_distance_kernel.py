"""envs/distance_kernel.py: the distance search as one Pallas kernel (here Pallas's interpreter) against
the XLA search and MuJoCo's mj_geomDistance, batched as one launch, and the env with it."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from netm_jax import envs
from netm_jax.envs import distance, distance_kernel
from netm_jax.envs.scene import load_scene
from netm_jax.validation import ConfigError


@pytest.fixture(scope="module")
def arms():
    """Capsule endpoints and boxes of 40 random arms and cube placements (turned cubes too), with
    MuJoCo's distance for every pair."""
    sc = load_scene()
    m, d = sc.model, mujoco.MjData(sc.model)
    rng = np.random.default_rng(1)
    rows, ref = [], []
    for _ in range(40):
        d.qpos[:] = rng.uniform(sc.joint_low, sc.joint_high)
        d.mocap_pos[sc.obstacle_mocap] = rng.uniform([0.0, -0.6, 0.0], [0.8, 0.6, 0.8], (3, 3))
        q = rng.normal(size=(3, 4))
        d.mocap_quat[sc.obstacle_mocap] = q / np.linalg.norm(q, axis=1, keepdims=True)
        mujoco.mj_kinematics(m, d)
        caps = sc.capsule_geoms
        p0, p1 = distance.capsule_endpoints(d.geom_xpos[caps], d.geom_xmat[caps].reshape(-1, 3, 3), sc.capsule_half_length)
        rows.append((p0, p1, d.geom_xpos[sc.box_geoms].copy(), d.geom_xmat[sc.box_geoms].reshape(-1, 3, 3).copy()))
        ref.append([[mujoco.mj_geomDistance(m, d, int(g), int(b), 0.5, None) for b in sc.box_geoms] for g in caps])
    stacked = [jnp.asarray(np.stack(x), jnp.float32) for x in zip(*rows)]
    full_mask = jnp.ones(sc.pair_mask.shape, bool)

    def pairs(search):
        one = lambda p0, p1, centre, rot: distance.arm_obstacle_distances(  # noqa: E731
            p0, p1, sc.capsule_radius, centre, rot, sc.box_half, full_mask, search)
        return np.asarray(jax.jit(jax.vmap(one))(*stacked))

    return pairs, np.array(ref), stacked, sc


def test_the_kernel_agrees_with_the_xla_search_and_with_mujoco(arms):
    pairs, ref, _, _ = arms
    ours = pairs(distance_kernel.build(interpret=True))
    xla = pairs(None)
    np.testing.assert_allclose(ours, xla, atol=2e-6)  # the same arithmetic, in another order of fusion
    near = (ref < 0.3) & (ref >= 0.0)
    assert near.sum() > 200
    assert np.abs(ours - ref)[near].max() < 1e-3
    assert ((ours <= 0) == (ref <= 0))[ref < 0.3].all()


def test_nested_vmaps_are_one_launch(arms):
    _, _, (p0, p1, centre, rot), sc = arms
    search = distance_kernel.build(interpret=True)
    l0 = distance.to_box_frame(p0[:, :, None, :] - centre[:, None], rot[:, None])
    lseg = distance.to_box_frame((p1 - p0)[:, :, None, :], rot[:, None])
    half = jnp.broadcast_to(jnp.asarray(sc.box_half, jnp.float32), l0.shape)
    f = jax.vmap(jax.vmap(jax.vmap(search)))  # configs x capsules x boxes
    jaxpr = str(jax.make_jaxpr(f)(l0, lseg, half))
    assert jaxpr.count("pallas_call") == 1
    expected, _ = distance.golden_section(distance._components(l0), distance._components(lseg), distance._components(half))
    np.testing.assert_allclose(np.asarray(f(l0, lseg, half)), np.asarray(expected), atol=2e-6)


def test_the_choice_is_validated_and_a_tpu_is_refused(monkeypatch):
    with pytest.raises(ConfigError, match="distances"):
        envs.make_config("static", "osr", "cpu", distances="kernels")
    distance_kernel.build.cache_clear()
    monkeypatch.setattr(jax, "default_backend", lambda: "tpu")
    try:
        with pytest.raises(ConfigError, match=r"env\.distances='kernel'.*'tpu'.*env\.distances='search'"):
            distance_kernel.build()
    finally:
        distance_kernel.build.cache_clear()


def test_the_env_steps_alike_with_either_search(monkeypatch):
    """The CPU backend's env (its task arithmetic is the MJX env's) with the kernel and without:
    the same observations, rewards and distances over an episode's first steps."""
    built, real_build = [], distance_kernel.build
    monkeypatch.setattr(distance_kernel, "build", lambda *a: built.append(a) or real_build(*a))
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.05, 0.05, (6, 3))
    out = {}
    for name in ("search", "kernel"):
        env = envs.make("dynamic", "osr", "cpu", distances=name)
        s = env.reset(jax.random.PRNGKey(3))
        rows = []
        for a in actions:
            s = env.step(s, a)
            rows.append((np.asarray(s.obs), float(s.reward), float(s.info["min_distance"])))
        out[name] = rows
        assert bool(built) == (name == "kernel")  # the env's step traced the kernel only when asked
    for (o1, r1, d1), (o2, r2, d2) in zip(out["search"], out["kernel"]):
        np.testing.assert_allclose(o1, o2, atol=1e-5)
        assert abs(r1 - r2) <= 1e-4 * max(1.0, abs(r1)) and abs(d1 - d2) < 1e-5
