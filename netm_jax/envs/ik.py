"""Damped-least-squares inverse kinematics for the end-effector position.

One iteration, given the current joints q, the end-effector position p and orientation R, and
their Jacobians (position Jp, rotation Jr, each 3 x 7):

    primary:   dq = Jp^T (Jp Jp^T + lambda^2 I)^-1 (p* - p)           (damped pseudo-inverse)
    secondary: dq += (I - Jp# Jp) [k_o Jr^T e_o + k_r (q_rest - q)]   (null space of the position task)

where e_o is the rotation error toward the gripper orientation of the ready pose (a soft
objective: it only uses what the position task leaves free), and k_r pulls toward the rest
posture so the redundant seventh degree of freedom does not drift. The step is capped at
``ik_max_step`` rad and the result clipped into the joint ranges (a small margin inside).

The update is backend-free: the MJX backend feeds it Jacobians from ``mjx.jac``, the CPU backend
from ``mujoco.mj_jacSite``; the arithmetic is this one function.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

LIMIT_MARGIN = 1e-3  # rad kept between IK results and the joint limits


def rotation_error(rot, rot_des):
    """Small-angle rotation vector taking ``rot`` to ``rot_des`` (both 3 x 3, world frame)."""
    return 0.5 * jnp.sum(jnp.cross(rot.T, rot_des.T), axis=0)


def inverse3(m):
    """Inverse of a 3 x 3 matrix by its adjugate: element-wise arithmetic that XLA fuses with its
    neighbours. ``jnp.linalg.solve`` is an LU factorisation, a pivot permutation and two
    triangular solves: on CPU LAPACK calls and a while loop, on the GPU solver kernels, four times
    a step. The IK's matrix J J^T + lambda^2 I is symmetric positive definite, eigenvalues
    >= lambda^2, so the adjugate is as accurate as LU here (tests/test_env_cpu.py)."""
    a, b, c = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    d, e, f = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    g, h, i = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    co = [
        [e * i - f * h, f * g - d * i, d * h - e * g],
        [c * h - b * i, a * i - c * g, b * g - a * h],
        [b * f - c * e, c * d - a * f, a * e - b * d],
    ]  # cofactors; the adjugate is their transpose
    det = a * co[0][0] + b * co[0][1] + c * co[0][2]
    adj = jnp.stack([jnp.stack([co[0][r], co[1][r], co[2][r]], axis=-1) for r in range(3)], axis=-2)
    return adj / det[..., None, None]


def dls_update(q, ee_pos, ee_rot, jacp, jacr, target, rot_des, q_rest, q_low, q_high, cfg):
    err = target - ee_pos
    eye3 = jnp.eye(3, dtype=q.dtype)
    jjt = jacp @ jacp.T + (cfg.ik_damping**2) * eye3
    jpinv = jacp.T @ inverse3(jjt)  # 7 x 3
    dq = jpinv @ err
    secondary = cfg.ik_orientation_gain * (jacr.T @ rotation_error(ee_rot, rot_des)) + cfg.ik_rest_gain * (q_rest - q)
    null = jnp.eye(q.shape[-1], dtype=q.dtype) - jpinv @ jacp
    dq = dq + null @ secondary
    norm = jnp.linalg.norm(dq)
    dq = dq * jnp.minimum(1.0, cfg.ik_max_step / jnp.maximum(norm, 1e-12))
    return jnp.clip(q + dq, q_low + LIMIT_MARGIN, q_high - LIMIT_MARGIN)


def hinge_jacobian(xaxis, xanchor, point):
    """Position and rotation Jacobians (3 x n) of ``point`` for a serial chain of hinge joints.

    For a hinge with world axis a through anchor o, a point p moves as a x (p - o) per radian.
    Every joint of the Panda is an ancestor of the end-effector, so this is the whole Jacobian;
    it needs only the joint frames from forward kinematics (no com_pos pass, no tree scan).
    It equals ``mujoco.mj_jacSite`` (tested). NumPy in, NumPy out (the CPU backend's path: no
    eager jax dispatch between MuJoCo calls); jax arrays or tracers in, jax out.
    """
    xp = np if isinstance(xaxis, np.ndarray) else jnp
    jacp = xp.cross(xaxis, point - xanchor).T
    return jacp, xaxis.T
