"""The generated scene: up to date with its builder, and faithful to the URDF."""

import subprocess
import sys
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from netm_jax.envs.scene import DEFAULT_SCENE, load_scene

sys.path.insert(0, str(DEFAULT_SCENE.parent))
build = pytest.importorskip("build", reason="mjcf/build.py needs example-robot-data")


def test_committed_scene_is_up_to_date():
    out = subprocess.run(
        [sys.executable, str(DEFAULT_SCENE.parent / "build.py"), "--check"], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr


def test_one_capsule_per_urdf_cylinder():
    root = ET.parse(build.find_urdf()).getroot()
    cylinders = sum(1 for c in root.iter("collision") if c.find("geometry")[0].tag == "cylinder")
    assert len(load_scene().capsule_geoms) == cylinders == 13


def test_kinematics_match_the_urdf_chain():
    """Forward kinematics from the URDF's joint origins (by hand, with NumPy) equal MuJoCo's."""
    root = ET.parse(build.find_urdf()).getroot()
    joints = {j.find("child").get("link"): j for j in root.findall("joint")}
    sc = load_scene()
    m, d = sc.model, mujoco.MjData(sc.model)
    q = np.random.default_rng(1).uniform(sc.joint_low, sc.joint_high)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)

    def rot(rpy):
        r, p, y = rpy
        rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
        ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
        rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
        return rz @ ry @ rx

    T = np.eye(4)
    chain = [f"panda_link{i}" for i in range(1, 9)] + ["panda_hand", "panda_hand_tcp"]
    for k, link in enumerate(chain):
        j = joints[link]
        o = j.find("origin")
        step = np.eye(4)
        step[:3, :3] = rot([float(v) for v in (o.get("rpy") or "0 0 0").split()])
        step[:3, 3] = [float(v) for v in o.get("xyz").split()]
        if j.get("type") == "revolute":
            step[:3, :3] = step[:3, :3] @ rot([0, 0, q[k]])
        T = T @ step
    assert np.allclose(T[:3, 3], d.site_xpos[sc.ee_site], atol=1e-6)


def test_arm_does_not_touch_obstacles_physically():
    sc = load_scene()
    assert sc.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert not sc.model.geom_contype[sc.capsule_geoms].any()


def test_table_pairs_exclude_the_base_links():
    sc = load_scene()
    names = [mujoco.mj_id2name(sc.model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in sc.capsule_geoms]
    table = {n for n, on in zip(names, sc.pair_mask[:, -1]) if on}
    assert not {"link0_c0", "link1_c0", "link2_c0"} & table
    assert {"hand_c0", "link7_c0"} <= table
    assert sc.pair_mask[:, :3].all()
