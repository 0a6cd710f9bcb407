"""Forward kinematics of the arm's hinge chain as a few fused element-wise kernels.

``mjx.kinematics`` is general: it walks the body tree level by level and handles every joint
type, free bodies and mocap bodies, which compiles to about 140 small fusions for this scene.
Our step needs it five times (four IK iterations and the final frames), and on the GPU the
protocol is latency-bound: each fusion is a kernel launch (docs/performance.md). Here
the arm is a fixed chain of bodies with at most one hinge each, known when the scene loads, so
its kinematics unrolls into quaternion arithmetic on a few numbers per body; written component
by component (no 3x3 dots), XLA fuses it into a handful of kernels.

The arithmetic is MuJoCo's own (``mj_kinematics``, engine_core_smooth.c), per body b with parent p:

    xpos_b  = xpos_p + R(xquat_p) body_pos_b
    xquat_b = xquat_p * body_quat_b
    hinge j of b:  xanchor_j = xpos_b + R(xquat_b) jnt_pos_j,   xaxis_j = R(xquat_b) jnt_axis_j
                   xquat_b  <- xquat_b * quat(jnt_axis_j, q_j - qpos0_j)
                   xpos_b   <- xanchor_j - R(xquat_b) jnt_pos_j
    site / geom s of b:  xpos_s = xpos_b + R(xquat_b) pos_s,   xmat_s = R(xquat_b * quat_s)

Tested against ``mujoco.mj_kinematics`` (tests/test_chain_fk.py). Scenes it cannot handle (a
joint other than a hinge, more than one joint in a body, an arm body under a mocap body) are
refused with a ConfigError naming the body; ``EnvConfig.fk="mjx"`` keeps ``mjx.kinematics``.
"""

from __future__ import annotations

import dataclasses
from typing import Tuple

import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from netm_jax.envs import ik
from netm_jax.validation import ConfigError


def quat_mul(a, b):
    """Hamilton product of quaternions (w, x, y, z) on the last axis."""
    aw, ax, ay, az = (a[..., i] for i in range(4))
    bw, bx, by, bz = (b[..., i] for i in range(4))
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_rotate(q, v):
    """R(q) v for a unit quaternion, as v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * jnp.cross(u, v)
    return v + w * t + jnp.cross(u, t)


def quat_to_mat(q):
    """The 3 x 3 rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (q[..., i] for i in range(4))
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


@dataclasses.dataclass(frozen=True)
class Chain:
    """The scene's constants the chain needs, resolved once (NumPy, static under jit)."""

    bodies: Tuple[int, ...]  # arm bodies in tree order (parents first)
    parent: Tuple[int, ...]  # each one's parent body (0: the world)
    joint: Tuple[int, ...]  # each one's hinge (-1: welded to its parent)
    body_pos: np.ndarray
    body_quat: np.ndarray
    jnt_pos: np.ndarray
    jnt_axis: np.ndarray
    qpos0: np.ndarray
    qadr: np.ndarray  # each joint's qpos address
    site: int
    site_body: int
    site_pos: np.ndarray
    site_quat: np.ndarray
    geoms: np.ndarray
    geom_body: Tuple[int, ...]
    geom_pos: np.ndarray
    geom_quat: np.ndarray


def chain(model: mujoco.MjModel, site: int, geoms: np.ndarray) -> Chain:
    """The chain from the world to ``site`` and to each of ``geoms``' bodies."""
    needed = {int(model.site_bodyid[site])} | {int(model.geom_bodyid[g]) for g in geoms}
    wanted = set()
    for b in needed:
        while b != 0:
            wanted.add(b)
            b = int(model.body_parentid[b])
    bodies = sorted(wanted)  # MuJoCo numbers bodies parents first
    joints = []
    for b in bodies:
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)
        if model.body_mocapid[b] >= 0:
            raise ConfigError(f"scene: arm body {name!r} is a mocap body; set fk='mjx' for such scenes")
        n = int(model.body_jntnum[b])
        if n > 1:
            raise ConfigError(
                f"scene: body {name!r} has {n} joints; fk='chain' takes at most one hinge a body (or set fk='mjx')"
            )
        j = int(model.body_jntadr[b]) if n else -1
        if n and model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ConfigError(
                f"scene: body {name!r} has a non-hinge joint; fk='chain' takes hinges only (or set fk='mjx')"
            )
        joints.append(j)
    if sorted(j for j in joints if j >= 0) != list(range(model.njnt)):
        raise ConfigError(
            f"scene: fk='chain' needs every joint on the way to the end-effector (has {model.njnt} joints); set "
            "fk='mjx'"
        )
    f = np.float32
    return Chain(
        bodies=tuple(bodies),
        parent=tuple(int(model.body_parentid[b]) for b in bodies),
        joint=tuple(joints),
        body_pos=model.body_pos.astype(f),
        body_quat=model.body_quat.astype(f),
        jnt_pos=model.jnt_pos.astype(f),
        jnt_axis=model.jnt_axis.astype(f),
        qpos0=model.qpos0.astype(f),
        qadr=model.jnt_qposadr.copy(),
        site=int(site),
        site_body=int(model.site_bodyid[site]),
        site_pos=model.site_pos[site].astype(f),
        site_quat=model.site_quat[site].astype(f),
        geoms=np.asarray(geoms),
        geom_body=tuple(int(model.geom_bodyid[g]) for g in geoms),
        geom_pos=model.geom_pos[geoms].astype(f),
        geom_quat=model.geom_quat[geoms].astype(f),
    )


@struct.dataclass
class Frames:
    site_pos: jnp.ndarray  # (3,)
    site_mat: jnp.ndarray  # (3, 3)
    xaxis: jnp.ndarray  # (njnt, 3) world joint axes, in joint order
    xanchor: jnp.ndarray  # (njnt, 3)
    geom_pos: jnp.ndarray  # (len(geoms), 3)
    geom_mat: jnp.ndarray  # (len(geoms), 3, 3)


def forward(c: Chain, qpos) -> Frames:
    """The site's and geoms' world frames and the hinges' world axes and anchors at ``qpos``."""
    dtype = qpos.dtype
    pos = {0: jnp.zeros(3, dtype)}
    quat = {0: jnp.array([1.0, 0.0, 0.0, 0.0], dtype)}
    axes, anchors = {}, {}
    half = 0.5 * (qpos[c.qadr] - c.qpos0[c.qadr])  # every joint's half angle at once: one cos, one sin
    cos, sin = jnp.cos(half), jnp.sin(half)
    for b, p, j in zip(c.bodies, c.parent, c.joint):
        xpos = pos[p] + quat_rotate(quat[p], c.body_pos[b])
        xquat = quat_mul(quat[p], c.body_quat[b])
        if j >= 0:
            anchors[j] = xpos + quat_rotate(xquat, c.jnt_pos[j])
            axes[j] = quat_rotate(xquat, c.jnt_axis[j])
            xquat = quat_mul(xquat, jnp.concatenate([cos[j : j + 1], sin[j] * c.jnt_axis[j]]))
            xpos = anchors[j] - quat_rotate(xquat, c.jnt_pos[j])
        pos[b], quat[b] = xpos, xquat / jnp.linalg.norm(xquat)
    order = sorted(axes)
    gb = list(c.geom_body)
    g_pos = jnp.stack([pos[b] for b in gb]) + quat_rotate(jnp.stack([quat[b] for b in gb]), c.geom_pos)
    g_quat = quat_mul(jnp.stack([quat[b] for b in gb]), c.geom_quat)
    s = c.site_body
    return Frames(
        site_pos=pos[s] + quat_rotate(quat[s], c.site_pos),
        site_mat=quat_to_mat(quat_mul(quat[s], c.site_quat)),
        xaxis=jnp.stack([axes[j] for j in order]),
        xanchor=jnp.stack([anchors[j] for j in order]),
        geom_pos=g_pos,
        geom_mat=quat_to_mat(g_quat),
    )


def kinematics(c: Chain, qpos):
    """The IK's inputs at ``qpos``: the end-effector position and orientation and its (position,
    rotation) Jacobians (``ik.hinge_jacobian`` from the hinges' world axes and anchors)."""
    f = forward(c, qpos)
    jacp, jacr = ik.hinge_jacobian(f.xaxis, f.xanchor, f.site_pos)
    return f.site_pos, f.site_mat, jacp, jacr
