"""Exact signed distance between the arm's capsules and box obstacles, in pure JAX.

A capsule is a segment p(t) = p0 + t (p1 - p0), t in [0, 1], swept by a radius r. Its signed
distance to a box is min_t sdf_box(p(t)) - r. The signed distance function of a convex set is
convex, and so is its restriction to a line, so the minimum over t is found by golden-section
search. We unroll a fixed number of iterations (no while loop: on a GPU that would be one kernel
launch per iteration; unrolled, XLA fuses the whole search into one elementwise kernel). With 40
iterations the bracket shrinks to 0.618^40 ~ 4e-9 of the segment length, far below the 1 mm the
tests ask for, so the result is exact for our purposes. Negative distances are penetration depths.

Everything broadcasts over leading dimensions: capsules x obstacles x batch in one call.
"""

from __future__ import annotations

import jax.numpy as jnp

GOLDEN = 0.6180339887498949
SEARCH_ITERATIONS = 40


def box_sdf(point, centre, rot, half):
    """Signed distance from ``point`` (..., 3) to boxes (centre (..., 3), rot (..., 3, 3), half (..., 3))."""
    local = jnp.einsum("...ji,...j->...i", rot, point - centre)  # R^T (p - c)
    q = jnp.abs(local) - half
    outside = jnp.sqrt(jnp.sum(jnp.maximum(q, 0.0) ** 2, axis=-1))
    inside = jnp.minimum(jnp.max(q, axis=-1), 0.0)
    return outside + inside


def segment_box_distance(p0, p1, centre, rot, half, iterations: int = SEARCH_ITERATIONS):
    """min over t in [0, 1] of box_sdf(p0 + t (p1 - p0)); returns (distance, t)."""
    seg = p1 - p0

    def f(t):
        return box_sdf(p0 + t[..., None] * seg, centre, rot, half)

    shape = jnp.broadcast_shapes(p0.shape[:-1], centre.shape[:-1], half.shape[:-1])
    a = jnp.zeros(shape, p0.dtype)
    b = jnp.ones(shape, p0.dtype)
    for _ in range(iterations):
        c = b - GOLDEN * (b - a)
        d = a + GOLDEN * (b - a)
        left = f(c) < f(d)
        b = jnp.where(left, d, b)
        a = jnp.where(left, a, c)
    t_mid = 0.5 * (a + b)
    # The ends are candidates too: the search converges to them only in the limit.
    ts = jnp.stack([jnp.zeros(shape, p0.dtype), t_mid, jnp.ones(shape, p0.dtype)], axis=-1)
    vals = jnp.stack([f(ts[..., 0]), f(ts[..., 1]), f(ts[..., 2])], axis=-1)
    k = jnp.argmin(vals, axis=-1)
    return jnp.take_along_axis(vals, k[..., None], -1)[..., 0], jnp.take_along_axis(ts, k[..., None], -1)[..., 0]


def capsule_endpoints(geom_xpos, geom_xmat, half_length):
    """World endpoints of capsules from MuJoCo's geom frames (the capsule axis is the local z)."""
    axis = geom_xmat[..., :, 2]  # geom_xmat: (..., 3, 3)
    offset = axis * half_length[..., None]
    return geom_xpos - offset, geom_xpos + offset


def arm_obstacle_distances(p0, p1, radius, box_centre, box_rot, box_half, mask):
    """Signed distances of every (capsule, box) pair, shape (..., n_capsules, n_boxes).

    ``mask[i, j]`` False drops a pair (returned as +inf): the table counts only for the links
    that can reach it.
    """
    d, _ = segment_box_distance(
        p0[..., :, None, :],
        p1[..., :, None, :],
        box_centre[..., None, :, :],
        box_rot[..., None, :, :, :],
        box_half[..., None, :, :],
    )
    d = d - radius[..., :, None]
    return jnp.where(mask, d, jnp.inf)


def closest(pair_distances):
    """(minimum distance, capsule index, box index) of a (..., n_capsules, n_boxes) array."""
    n_boxes = pair_distances.shape[-1]
    flat = pair_distances.reshape(pair_distances.shape[:-2] + (-1,))
    k = jnp.argmin(flat, axis=-1)
    return jnp.min(flat, axis=-1), k // n_boxes, k % n_boxes
