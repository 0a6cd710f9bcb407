"""Arithmetic on components: a vector is a tuple of three arrays, a quaternion of four, a rotation matrix
of nine (row-major), each entry an array or a Python float.

The IK kernel (``envs/ik_kernel.py``) runs the hinge chain's arithmetic in a GPU thread's registers,
written component by component. Where an entry is a Python float (one of the scene's constants), a
product with 0 or 1 and a sum with 0 fold away at trace time, so the kernel holds only the arithmetic
the chain really needs.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np


def is_const(x, value) -> bool:
    return isinstance(x, float) and x == value


def mul(a, b):
    if is_const(a, 0.0) or is_const(b, 0.0):
        return 0.0
    if is_const(a, 1.0):
        return b
    if is_const(b, 1.0):
        return a
    if is_const(a, -1.0):
        return neg(b)
    if is_const(b, -1.0):
        return neg(a)
    return a * b


def neg(a):
    return -a


def add(*xs):
    total = 0.0
    for x in xs:
        if not is_const(x, 0.0):
            total = x if is_const(total, 0.0) else total + x
    return total


def sub(a, b):
    if is_const(b, 0.0):
        return a
    return neg(b) if is_const(a, 0.0) else a - b


def dot(u, v):
    return add(*(mul(a, b) for a, b in zip(u, v)))


def cross(u, v):
    return (
        sub(mul(u[1], v[2]), mul(u[2], v[1])),
        sub(mul(u[2], v[0]), mul(u[0], v[2])),
        sub(mul(u[0], v[1]), mul(u[1], v[0])),
    )


def vadd(u, v):
    return tuple(add(a, b) for a, b in zip(u, v))


def vsub(u, v):
    return tuple(sub(a, b) for a, b in zip(u, v))


def scale(s, v):
    return tuple(mul(s, x) for x in v)


def quat_mul(a, b):
    """Hamilton product, as ``chain_fk.quat_mul``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        sub(sub(sub(mul(aw, bw), mul(ax, bx)), mul(ay, by)), mul(az, bz)),
        sub(add(mul(aw, bx), mul(ax, bw), mul(ay, bz)), mul(az, by)),
        add(sub(mul(aw, by), mul(ax, bz)), mul(ay, bw), mul(az, bx)),
        add(sub(mul(aw, bz), mul(ay, bx)), mul(ax, by), mul(az, bw)),
    )


def quat_rotate(q, v):
    """R(q) v = v + 2 w (u x v) + 2 u x (u x v), as ``chain_fk.quat_rotate``."""
    w, u = q[0], q[1:]
    t = scale(2.0, cross(u, v))
    return vadd(vadd(v, scale(w, t)), cross(u, t))


def quat_to_mat(q):
    """Row-major 3 x 3 rotation matrix (9 components), as ``chain_fk.quat_to_mat``."""
    w, x, y, z = q

    def m(a, b):
        return mul(2.0, mul(a, b))

    return (
        sub(sub(1.0, m(y, y)), m(z, z)),
        sub(m(x, y), m(w, z)),
        add(m(x, z), m(w, y)),
        add(m(x, y), m(w, z)),
        sub(sub(1.0, m(x, x)), m(z, z)),
        sub(m(y, z), m(w, x)),
        sub(m(x, z), m(w, y)),
        add(m(y, z), m(w, x)),
        sub(sub(1.0, m(x, x)), m(y, y)),
    )


def floats(a) -> tuple:
    return tuple(float(x) for x in np.asarray(a, np.float64).ravel())


def normalise(q):
    if all(isinstance(x, float) for x in q):
        n = math.sqrt(sum(x * x for x in q))
        return tuple(x / n for x in q)
    inv = 1.0 / jnp.sqrt(dot(q, q))
    return scale(inv, q)
