"""Exact signed distance between the arm's capsules and box obstacles, in pure JAX.

A capsule is a segment p(t) = p0 + t (p1 - p0), t in [0, 1], swept by a radius r. Its signed
distance to a box is min_t sdf_box(p(t)) - r. The signed distance function of a convex set is
convex, and so is its restriction to a line, so the minimum over t is found by golden-section
search: a fixed number of iterations, one evaluation of the distance each. On a GPU they are
unrolled (no while loop: that would be one kernel launch per iteration), and each is elementwise
only (the segment is turned into each box's frame once, and the box's three axes are written out,
not reduced over), so XLA fuses the search into few kernels. On a CPU they run as a loop, which
compiles in a twentieth of the time (:mod:`netm_jax.envs.loops`). With 24 iterations the bracket
shrinks to 0.618^24 ~ 1e-5 of the segment length, 3 um on the longest capsule (28 cm): a dense
scan of the segment agrees to float32 round-off (tests/test_distance.py), as it did with 40.
Negative distances are penetration depths.

Everything broadcasts over leading dimensions: capsules x obstacles x batch in one call.
"""

from __future__ import annotations

import jax.numpy as jnp

from netm_jax.envs import loops

GOLDEN = 0.6180339887498949
SEARCH_ITERATIONS = 24


def to_box_frame(vector, rot):
    """R^T v for boxes' rotations ``rot`` (..., 3, 3), written out term by term. An einsum here
    lowers to a dot, and a sum over the axis of 3 to a reduction: XLA fuses neither with the
    arithmetic around it, so on the GPU each would be a kernel of its own, twice per search
    iteration below. Everything on the search's path is elementwise instead."""
    return (
        rot[..., 0, :] * vector[..., 0, None]
        + rot[..., 1, :] * vector[..., 1, None]
        + rot[..., 2, :] * vector[..., 2, None]
    )


def _components(x):
    return x[..., 0], x[..., 1], x[..., 2]


def box_sdf(p, half):
    """Signed distance of a point ``p`` (a 3-tuple of arrays: its components), in a box's own frame,
    to the box of half extents ``half`` (a 3-tuple). On components: the search below slices no
    (..., 3) array (see golden_section)."""
    qx, qy, qz = (jnp.abs(pi) - hi for pi, hi in zip(p, half))  # three terms, not a reduction (see to_box_frame)
    outside = jnp.sqrt(jnp.maximum(qx, 0.0) ** 2 + jnp.maximum(qy, 0.0) ** 2 + jnp.maximum(qz, 0.0) ** 2)
    inside = jnp.minimum(jnp.maximum(jnp.maximum(qx, qy), qz), 0.0)
    return outside + inside


def golden_section(l0, lseg, half, iterations: int = SEARCH_ITERATIONS):
    """min over t in [0, 1] of ``box_sdf(l0 + t lseg, half)``, on components (3-tuples of arrays of
    one shape: the segment's start and direction in the box's frame, the half extents); returns
    (distance, t). Elementwise only, the end candidates chosen by ``where`` (not a stack, an argmin
    and a gather): on an H100 XLA fuses the whole unrolled search into two kernels, 4 us a step at
    48 environments, where the same search on (..., 3) arrays, its ends picked by argmin, was about
    30 kernels and 41 us (benchmarks/step_profile.py). A Pallas kernel of the search was no faster."""

    def f(t):
        return box_sdf(tuple(a + t * b for a, b in zip(l0, lseg)), half)

    shape = jnp.broadcast_shapes(*(jnp.shape(x) for x in (*l0, *lseg, *half)))
    dtype = jnp.result_type(*l0, *lseg)
    zero, one = jnp.zeros(shape, dtype), jnp.ones(shape, dtype)
    a, b = zero, one
    c = b - GOLDEN * (b - a)
    d = a + GOLDEN * (b - a)

    # Golden-section search proper: of the two interior points, the one kept becomes the next
    # bracket's other interior point (1 - GOLDEN = GOLDEN^2), so each iteration evaluates f once.
    def iteration(carry):
        a, b, c, d, fc, fd = carry
        left = fc < fd  # the minimum is in [a, d]: d becomes b, c becomes d, a new c
        a, b = jnp.where(left, a, c), jnp.where(left, d, b)
        new = jnp.where(left, b - GOLDEN * (b - a), a + GOLDEN * (b - a))
        f_new = f(new)
        c, d = jnp.where(left, new, d), jnp.where(left, c, new)
        fc, fd = jnp.where(left, f_new, fd), jnp.where(left, fc, f_new)
        return a, b, c, d, fc, fd

    a, b, *_ = loops.repeat(iterations, iteration, (a, b, c, d, f(c), f(d)))
    # The ends are candidates too: the search converges to them only in the limit. The first of
    # the three smallest wins (start, middle, end), as an argmin would pick.
    t_mid = 0.5 * (a + b)
    dist, t = f(zero), zero
    for t_k in (t_mid, one):
        f_k = f(t_k)
        better = f_k < dist
        dist, t = jnp.where(better, f_k, dist), jnp.where(better, t_k, t)
    return dist, t


def segment_box_distance(p0, p1, centre, rot, half, iterations: int = SEARCH_ITERATIONS):
    """min over t in [0, 1] of the boxes' (centre (..., 3), rot (..., 3, 3), half (..., 3)) signed
    distance at p0 + t (p1 - p0); returns (distance, t)."""
    # The segment goes into each box's frame once; the search is then elementwise only, which XLA
    # fuses into a few kernels instead of a rotation per evaluation.
    l0 = to_box_frame(p0 - centre, rot)
    lseg = to_box_frame(p1 - p0, rot)
    return golden_section(_components(l0), _components(lseg), _components(half), iterations)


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
