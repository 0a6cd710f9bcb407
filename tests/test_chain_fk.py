"""envs/chain_fk.py against MuJoCo C's mj_kinematics: the site, the arm's capsule geoms and the
hinges' world axes and anchors, at random joint angles inside the limits."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from netm_jax.envs import chain_fk
from netm_jax.envs.scene import load_scene
from netm_jax.validation import ConfigError


@pytest.fixture(scope="module")
def scene():
    return load_scene()


def test_frames_equal_mujoco_kinematics(scene):
    m = scene.model
    d = mujoco.MjData(m)
    c = chain_fk.chain(m, scene.ee_site, scene.capsule_geoms)
    forward = jax.jit(jax.vmap(lambda q: chain_fk.forward(c, q)))
    rng = np.random.default_rng(0)
    qs = rng.uniform(scene.joint_low, scene.joint_high, size=(16, m.nq))
    got = forward(jnp.asarray(qs, jnp.float32))
    for i, q in enumerate(qs):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(got.site_pos[i], d.site_xpos[scene.ee_site], atol=2e-6)
        np.testing.assert_allclose(got.site_mat[i], d.site_xmat[scene.ee_site].reshape(3, 3), atol=2e-6)
        np.testing.assert_allclose(got.geom_pos[i], d.geom_xpos[scene.capsule_geoms], atol=2e-6)
        np.testing.assert_allclose(got.geom_mat[i], d.geom_xmat[scene.capsule_geoms].reshape(-1, 3, 3), atol=2e-6)
        np.testing.assert_allclose(got.xaxis[i], d.xaxis, atol=2e-6)
        np.testing.assert_allclose(got.xanchor[i], d.xanchor, atol=2e-6)


def test_quaternion_helpers_match_mujoco():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(2, 4))
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v = rng.normal(size=3)
    ab, rv, mat = np.zeros(4), np.zeros(3), np.zeros(9)
    mujoco.mju_mulQuat(ab, a, b)
    mujoco.mju_rotVecQuat(rv, v, a)
    mujoco.mju_quat2Mat(mat, a)
    np.testing.assert_allclose(chain_fk.quat_mul(jnp.asarray(a), jnp.asarray(b)), ab, atol=1e-6)
    np.testing.assert_allclose(chain_fk.quat_rotate(jnp.asarray(a), jnp.asarray(v)), rv, atol=1e-6)
    np.testing.assert_allclose(chain_fk.quat_to_mat(jnp.asarray(a)), mat.reshape(3, 3), atol=1e-6)


def test_a_scene_it_cannot_unroll_is_refused_by_name():
    m = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body name='ball'><freejoint/><geom type='capsule' size='.1 .1'/>"
        "<site name='s'/></body></worldbody></mujoco>"
    )
    with pytest.raises(ConfigError, match="'ball' has a non-hinge joint"):
        chain_fk.chain(m, 0, np.array([0]))
