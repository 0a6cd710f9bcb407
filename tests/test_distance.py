"""The analytic capsule-box distance against MuJoCo's own mj_geomDistance."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from netm_jax.envs import distance, loops
from netm_jax.envs.scene import load_scene


@pytest.fixture(scope="module")
def pairs():
    """Our distances and MuJoCo's for every capsule-box pair over random arms and cube positions."""
    sc = load_scene()
    m, d = sc.model, mujoco.MjData(sc.model)
    rng = np.random.default_rng(0)
    f = jax.jit(distance.arm_obstacle_distances)
    ours, ref = [], []
    full_mask = jnp.ones(sc.pair_mask.shape, bool)
    for _ in range(150):
        d.qpos[:] = rng.uniform(sc.joint_low, sc.joint_high)
        d.mocap_pos[sc.obstacle_mocap] = rng.uniform([0.0, -0.6, 0.0], [0.8, 0.6, 0.8], (3, 3))
        # Turned cubes too (the scene's stay axis-aligned): the rotation into a box's frame is checked.
        q = rng.normal(size=(3, 4))
        d.mocap_quat[sc.obstacle_mocap] = q / np.linalg.norm(q, axis=1, keepdims=True)
        mujoco.mj_kinematics(m, d)
        caps = sc.capsule_geoms
        p0, p1 = distance.capsule_endpoints(
            d.geom_xpos[caps], d.geom_xmat[caps].reshape(-1, 3, 3), sc.capsule_half_length
        )
        D = f(
            p0,
            p1,
            sc.capsule_radius,
            d.geom_xpos[sc.box_geoms],
            d.geom_xmat[sc.box_geoms].reshape(-1, 3, 3),
            sc.box_half,
            full_mask,
        )
        ours.append(np.asarray(D))
        ref.append([[mujoco.mj_geomDistance(m, d, int(g), int(b), 0.5, None) for b in sc.box_geoms] for g in caps])
    return np.array(ours), np.array(ref)


def test_matches_mj_geom_distance_within_1mm(pairs):
    ours, ref = pairs
    near = (ref < 0.3) & (ref >= 0.0)
    assert near.sum() > 1000
    err = np.abs(ours - ref)[near]
    assert err.max() < 1e-3, err.max()


def test_penetration_sign_agrees(pairs):
    # Penetration depths differ by definition when a capsule passes deep through a box (ours is
    # the exact signed distance of the deepest point; MuJoCo's is its collider's contact depth),
    # but whether a pair collides must agree.
    ours, ref = pairs
    near = ref < 0.3
    assert ((ours <= 0) == (ref <= 0))[near].all()
    assert (ref < 0).sum() > 50


def test_segment_box_hand_cases():
    eye = jnp.eye(3)
    half = jnp.array([0.5, 0.5, 0.5])
    c = jnp.zeros(3)
    # Segment parallel to a face, 1 m above the top: distance 0.5.
    d, _ = distance.segment_box_distance(jnp.array([-2.0, 0, 1.0]), jnp.array([2.0, 0, 1.0]), c, eye, half)
    assert np.isclose(d, 0.5, atol=1e-6)
    # Segment through the centre: deepest point is the centre, sdf = -0.5.
    d, t = distance.segment_box_distance(jnp.array([-2.0, 0, 0]), jnp.array([2.0, 0, 0]), c, eye, half)
    assert np.isclose(d, -0.5, atol=1e-6) and np.isclose(t, 0.5, atol=1e-3)
    # Closest at an end point: towards a corner.
    d, t = distance.segment_box_distance(jnp.array([1.5, 1.5, 1.5]), jnp.array([3.0, 3.0, 3.0]), c, eye, half)
    assert np.isclose(d, np.sqrt(3.0), atol=1e-6) and t == 0.0


def test_closest_pair():
    pair = jnp.array([[0.3, 0.2, jnp.inf], [0.5, -0.1, 0.4]])
    d, cap, box = distance.closest(pair)
    assert np.isclose(d, -0.1) and int(cap) == 1 and int(box) == 1


@pytest.mark.parametrize("unrolled", [False, True], ids=["loop", "unrolled"])
def test_search_finds_the_minimum_of_a_dense_scan(unrolled, monkeypatch):
    """The golden-section search against numpy: the box's signed distance at 20,001 points along
    each segment (turned boxes, segments up to 0.3 m, through and beside the boxes). Both forms of
    the search: the loop the CPU runs and the unrolled one a GPU runs (envs/loops.py)."""
    monkeypatch.setattr(loops, "unrolled", lambda: unrolled)
    rng = np.random.default_rng(1)
    n = 200
    quats = rng.normal(size=(n, 4))
    rots = np.stack([_quat_to_mat(q / np.linalg.norm(q)) for q in quats])
    centre = rng.uniform(-0.2, 0.2, (n, 3))
    half = rng.uniform(0.02, 0.1, (n, 3))
    p0 = rng.uniform(-0.3, 0.3, (n, 3))
    direction = rng.normal(size=(n, 3))
    p1 = p0 + direction / np.linalg.norm(direction, axis=1, keepdims=True) * rng.uniform(0.01, 0.3, (n, 1))

    t = np.linspace(0.0, 1.0, 20001)
    pts = p0[:, None] + t[None, :, None] * (p1 - p0)[:, None]
    local = np.einsum("nji,ntj->nti", rots, pts - centre[:, None])  # R^T (p - c)
    q = np.abs(local) - half[:, None]
    sdf = np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(-1), 0.0)
    ref = sdf.min(axis=1)

    def f32(a):
        return jnp.asarray(a, jnp.float32)

    # A fresh function for each form: jit's cache is keyed by the function, not by what it reads when traced.
    search = jax.jit(lambda *a: distance.segment_box_distance(*a))
    ours, _ = search(f32(p0), f32(p1), f32(centre), f32(rots), f32(half))
    assert (ref < 0).sum() > 5 and (ref > 0).sum() > 100  # both sides of the surface are exercised
    # The scan's spacing (1.5e-5 m at most) bounds its own error; the search may only be better.
    np.testing.assert_allclose(np.asarray(ours), ref, atol=1e-5)


def _quat_to_mat(q):
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


def test_repeat_is_a_loop_on_the_cpu_and_unrolled_elsewhere(monkeypatch):
    """envs/loops.py: the same arithmetic either way; a while loop only where the backend keeps loops."""
    for want in (False, True):
        monkeypatch.setattr(loops, "unrolled", lambda: want)
        text = jax.jit(lambda x: loops.repeat(3, lambda c: c * 2.0, x)).lower(1.0).as_text()
        assert ("stablehlo.while" in text) is (not want), want
        assert float(jax.jit(lambda x: loops.repeat(3, lambda c: c * 2.0, x))(1.0)) == 8.0
    monkeypatch.undo()
    assert loops.unrolled() is (jax.default_backend() != "cpu")
