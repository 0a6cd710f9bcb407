"""The step's inverse kinematics, and in kinematic dynamics its final frames, as one GPU kernel.

On the GPU the protocol is latency-bound: a step costs about 1.4 us a kernel, and the IK's four passes
of ``mjx.kinematics`` with their damped-least-squares updates are about 140-160 of a step's 300-330
kernels, the final frames 23-29 more. Written as XLA ops, the arm's hinge chain
does not fuse into fewer: ``fk="chain"`` (``envs/chain_fk.py``), the same arithmetic component by
component, became 807 kernels, because XLA's GPU fusion will not duplicate a value into many
consumers and so splits a long dependent chain at nearly every shared value. A kernel of our own
has no such limit: here each GPU thread takes one environment and runs the whole IK in registers,
a loop over the iterations whose body (forward kinematics, Jacobian, update) is straight-line code,
then the frames.

The arithmetic is ``chain_fk.forward`` and ``ik.dls_update``'s, written on components: a vector is a
tuple of 3 arrays (or Python floats, where it is a constant of the scene), a quaternion a tuple of 4,
a 3 x 3 matrix a tuple of 9 in row-major order. Constants stay Python floats until they meet an
array, so the fixed transforms of the chain fold at trace time, and a product with a constant 0 or
1 is no instruction at all. :func:`solve` runs on any arrays: as ordinary jax ops (the reference the
tests compare with ``ik.dls_update`` and ``mujoco.mj_kinematics``) or inside the Pallas kernel on a
block of environments (:func:`build`), one thread an environment.

``EnvConfig.fk="kernel"`` selects it (the MJX backend; on a CPU the kernel runs in Pallas's
interpreter, for the tests). The kernel is batched by ``jax.custom_batching.custom_vmap``: however
many vmaps (envs, seeds, runs) surround the step, they flatten into one launch over all their
environments, instead of Pallas's own batching rule adding a grid axis per vmap.

Pallas's Triton backend, which this kernel is written for, is deprecated from JAX 0.11 (not removed);
when a JAX drops it, the kernel needs a Mosaic GPU port (``docs/environment.md``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Tuple

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pl_triton

from netm_jax.envs import chain_fk, ik
from netm_jax.envs.components import (
    add,
    cross,
    dot,
    floats,
    mul,
    normalise,
    quat_mul,
    quat_rotate,
    quat_to_mat,
    scale,
    sub,
    vadd,
    vsub,
)
from netm_jax.validation import ConfigError

BLOCK = 128  # environments a kernel instance takes: one per GPU thread, four warps


# -- the plan: the chain and the IK's constants, resolved once -----------------------------------
@dataclasses.dataclass(frozen=True)
class Plan:
    chain: chain_fk.Chain
    iterations: int
    damping: float
    orientation_gain: float
    rest_gain: float
    max_step: float
    q_rest: Tuple[float, ...]
    q_low: Tuple[float, ...]  # the joint limits less ik.LIMIT_MARGIN
    q_high: Tuple[float, ...]
    rot_des: Tuple[float, ...]  # row-major 3 x 3
    final_frames: bool  # also the site's and geoms' frames at the result (kinematic dynamics)

    @property
    def nq(self) -> int:
        return len(self.q_rest)

    @property
    def n_geoms(self) -> int:
        return len(self.chain.geom_body)


def plan(chain: chain_fk.Chain, cfg, q_rest, q_low, q_high, rot_des, final_frames: bool) -> Plan:
    if int(cfg.ik_iterations) < 2 and jax.default_backend() == "gpu":
        # With one trip the compilers inline the loop, and the straight-line body is what would not compile:
        # on an H200 one iteration's kernel did not finish in 90 s in three of four tries (with and without
        # the final frames), four iterations compile in 3-36 s.
        raise ConfigError(
            f"env.ik_iterations={cfg.ik_iterations} with env.fk='kernel': on a GPU the kernel needs "
            "env.ik_iterations >= 2 "
            "(one iteration's kernel did not finish compiling in 90 s on an H200); use env.ik_iterations >= 2 or "
            "env.fk='mjx'"
        )
    return Plan(
        chain=chain,
        iterations=int(cfg.ik_iterations),
        damping=float(cfg.ik_damping),
        orientation_gain=float(cfg.ik_orientation_gain),
        rest_gain=float(cfg.ik_rest_gain),
        max_step=float(cfg.ik_max_step),
        q_rest=floats(q_rest),
        q_low=tuple(x + ik.LIMIT_MARGIN for x in floats(q_low)),
        q_high=tuple(x - ik.LIMIT_MARGIN for x in floats(q_high)),
        rot_des=floats(rot_des),
        final_frames=bool(final_frames),
    )


# -- the arithmetic ----------------------------------------------------------------------------
def forward(c: chain_fk.Chain, q):
    """``chain_fk.forward`` on components: ``q`` a sequence of qpos entries. Returns the site's
    position (3) and matrix (9), the hinges' world axes and anchors in joint order, and per geom of
    the chain its position (3) and matrix (9)."""
    pos = {0: (0.0, 0.0, 0.0)}
    quat = {0: (1.0, 0.0, 0.0, 0.0)}
    axes, anchors = {}, {}
    for b, p, j in zip(c.bodies, c.parent, c.joint):
        xpos = vadd(pos[p], quat_rotate(quat[p], floats(c.body_pos[b])))
        xquat = quat_mul(quat[p], floats(c.body_quat[b]))
        if j >= 0:
            jpos, jaxis = floats(c.jnt_pos[j]), floats(c.jnt_axis[j])
            anchors[j] = vadd(xpos, quat_rotate(xquat, jpos))
            axes[j] = quat_rotate(xquat, jaxis)
            half = 0.5 * (q[int(c.qadr[j])] - float(c.qpos0[c.qadr[j]]))
            cos, sin = jnp.cos(half), jnp.sin(half)
            xquat = quat_mul(xquat, (cos, *scale(sin, jaxis)))
            xpos = vsub(anchors[j], quat_rotate(xquat, jpos))
        pos[b], quat[b] = xpos, normalise(xquat)
    order = sorted(axes)
    s = c.site_body
    site_pos = vadd(pos[s], quat_rotate(quat[s], floats(c.site_pos)))
    site_mat = quat_to_mat(quat_mul(quat[s], floats(c.site_quat)))
    geoms = [
        (
            vadd(pos[b], quat_rotate(quat[b], floats(c.geom_pos[g]))),
            quat_to_mat(quat_mul(quat[b], floats(c.geom_quat[g]))),
        )
        for g, b in enumerate(c.geom_body)
    ]
    return site_pos, site_mat, [axes[j] for j in order], [anchors[j] for j in order], geoms


def _inverse3(m):
    """Adjugate inverse of a row-major 3 x 3 (as ``ik.inverse3``)."""
    a, b, c, d, e, f, g, h, i = m
    co = (
        e * i - f * h,
        f * g - d * i,
        d * h - e * g,
        c * h - b * i,
        a * i - c * g,
        b * g - a * h,
        b * f - c * e,
        c * d - a * f,
        a * e - b * d,
    )  # cofactor rows; the adjugate is their transpose
    inv_det = 1.0 / (a * co[0] + b * co[1] + c * co[2])
    return tuple(co[3 * col + row] * inv_det for row in range(3) for col in range(3))


def dls_update(p: Plan, q, ee, rot, axes, anchors, target):
    """``ik.dls_update`` on components, the Jacobian from the hinges (``ik.hinge_jacobian``)."""
    jacp = [cross(a, vsub(ee, o)) for a, o in zip(axes, anchors)]  # column j of the 3 x n position Jacobian
    err = vsub(target, ee)
    lam2 = p.damping**2
    jjt = tuple(
        add(dot([col[r] for col in jacp], [col[k] for col in jacp]), lam2 if r == k else 0.0)
        for r in range(3)
        for k in range(3)
    )
    inv = _inverse3(jjt)
    jpinv = [
        tuple(add(*(mul(col[r], inv[3 * r + k]) for r in range(3))) for k in range(3)) for col in jacp
    ]  # row j of J^T (JJ^T)^-1
    rot_cols = [(rot[k], rot[3 + k], rot[6 + k]) for k in range(3)]
    des_cols = [(p.rot_des[k], p.rot_des[3 + k], p.rot_des[6 + k]) for k in range(3)]
    e_o = scale(
        0.5,
        vadd(vadd(cross(rot_cols[0], des_cols[0]), cross(rot_cols[1], des_cols[1])), cross(rot_cols[2], des_cols[2])),
    )
    secondary = [
        add(mul(p.orientation_gain, dot(a, e_o)), mul(p.rest_gain, sub(p.q_rest[j], q[j]))) for j, a in enumerate(axes)
    ]
    j_sec = [
        dot([col[r] for col in jacp], secondary) for r in range(3)
    ]  # J s: the null-space projection as (I - J# J) s = s - J# (J s)
    dq = [add(dot(row, err), sub(s, dot(row, j_sec))) for row, s in zip(jpinv, secondary)]
    norm = jnp.sqrt(dot(dq, dq))
    step = jnp.minimum(1.0, p.max_step / jnp.maximum(norm, 1e-12))
    return [jnp.minimum(jnp.maximum(qj + d * step, lo), hi) for qj, d, lo, hi in zip(q, dq, p.q_low, p.q_high)]


def solve(p: Plan, q, target):
    """The IK's iterations from joints ``q`` (a sequence of qpos entries) toward ``target`` (3),
    each from the forward kinematics at its start; then, with ``final_frames``, the frames at the
    result. Returns (q, site_pos, site_mat, geom_pos list, geom_mat list), the last four None
    without ``final_frames``. The chain is hinges only, so joint j's qpos entry is j (as
    ``ik.dls_update`` takes it too)."""

    def iteration(_, q):
        ee, rot, axes, anchors, _ = forward(p.chain, list(q))
        return tuple(dls_update(p, list(q), ee, rot, axes, anchors, target))

    # A loop, not unrolled: the body is about 2,000 scalar ops. With four copies of it the env step did
    # not finish compiling in 3 minutes on an H200 (nor a training chunk in 5), and the CPU's interpreter
    # took 80 s (the loop: 5 s).
    dtype = jnp.result_type(*q)
    q = list(jax.lax.fori_loop(0, p.iterations, iteration, tuple(jnp.asarray(x, dtype) for x in q)))
    if not p.final_frames:
        return q, None, None, None, None
    ee, rot, _, _, geoms = forward(p.chain, q)
    return q, ee, rot, [g[0] for g in geoms], [g[1] for g in geoms]


# -- the kernel ---------------------------------------------------------------------------------
def _out_rows(p: Plan) -> int:
    return p.nq + (3 + 9 + 12 * p.n_geoms if p.final_frames else 0)


def _pow2(n: int) -> int:
    return 1 << max(0, (n - 1).bit_length())


def _flat_outputs(p: Plan, like, result):
    q, ee, rot, gpos, gmat = result
    rows = list(q)
    if p.final_frames:
        rows += list(ee) + list(rot) + [x for v in gpos for x in v] + [x for m in gmat for x in m]
    return [
        jnp.broadcast_to(jnp.asarray(r, like.dtype), like.shape) for r in rows
    ]  # a constant frame (a geom on the base) is a float


def _kernel(p: Plan, x_ref, o_ref):
    x = [x_ref[r, :] for r in range(p.nq + 3)]
    for r, v in enumerate(_flat_outputs(p, x[0], solve(p, x[: p.nq], x[p.nq :]))):
        o_ref[r, :] = v


def _launch(p: Plan, interpret: bool, q, target):
    """One pallas_call over every environment in ``q``'s leading dimensions."""
    lead = q.shape[:-1]
    n = math.prod(lead)
    x = jnp.concatenate([q.reshape(n, p.nq), target.reshape(n, 3)], axis=-1).astype(jnp.float32).T
    block = min(BLOCK, max(16, _pow2(n)))
    cols = -(-n // block) * block
    in_rows, out_rows = _pow2(p.nq + 3), _out_rows(p)
    # Padding rows and columns are zeros: finite joints, a well-posed IK (J J^T + lambda^2 I is
    # invertible), results dropped.
    x = jnp.pad(x, ((0, in_rows - (p.nq + 3)), (0, cols - n)))
    out = pl.pallas_call(
        functools.partial(_kernel, p),
        out_shape=jax.ShapeDtypeStruct((_pow2(out_rows), cols), jnp.float32),
        grid=(cols // block,),
        in_specs=[pl.BlockSpec((in_rows, block), lambda i: (0, i))],
        out_specs=pl.BlockSpec((_pow2(out_rows), block), lambda i: (0, i)),
        interpret=interpret,
        compiler_params=pl_triton.CompilerParams(
            num_warps=max(1, block // 32)
        ),  # Triton (not Mosaic GPU): a thread an environment
        name="netm_ik",
    )(x)
    out = out[:out_rows, :n].T.reshape(*lead, out_rows).astype(q.dtype)
    q_new = out[..., : p.nq]
    if not p.final_frames:
        return q_new, None
    g = p.n_geoms
    o = p.nq
    frames = chain_fk.Frames(
        site_pos=out[..., o : o + 3],
        site_mat=out[..., o + 3 : o + 12].reshape(*lead, 3, 3),
        xaxis=None,
        xanchor=None,
        geom_pos=out[..., o + 12 : o + 12 + 3 * g].reshape(*lead, g, 3),
        geom_mat=out[..., o + 12 + 3 * g :].reshape(*lead, g, 3, 3),
    )
    return q_new, frames


def build(p: Plan, interpret: bool | None = None):
    """``f(q, target) -> (q, frames)``: the IK (and with ``final_frames`` the frames as a
    ``chain_fk.Frames`` without its axes and anchors; else None) as one kernel. ``interpret``:
    None = the compiled kernel on a GPU host; on a CPU host Pallas's interpreter, or the compiled
    kernel where the program is lowered for a GPU (decided when lowered). With ``interpret=None``
    on a backend that is neither (a TPU), a ``ConfigError`` naming ``env.fk``."""
    backend = jax.default_backend()
    if interpret is None and backend not in ("cpu", "gpu"):
        # Pallas's Triton lowering serves GPUs only; elsewhere the failure would come from deep
        # inside the first step's lowering.
        raise ConfigError(
            "env.fk='kernel' runs on a GPU (a Triton kernel) or on the CPU (Pallas's interpreter); this host's JAX "
            f"backend is {backend!r}: use env.fk='mjx'"
        )

    @jax.custom_batching.custom_vmap
    def fused(q, target):
        if interpret is not None:
            return _launch(p, interpret, q, target)
        if backend != "cpu":
            # On a GPU host only the kernel is traced: each branch traces the kernel's body again
            # (about 4 s on the 2-core CPU), and there it would sit on every program's start-up.
            return _launch(p, False, q, target)
        # On a CPU host, chosen when lowered, for the platform lowered for: a program traced here
        # and lowered for "cuda" (jax.jit(...).trace(...).lower(lowering_platforms=("cuda",))) holds the Triton
        # kernel and nothing of the interpreter; lowered for the CPU, the interpreter.
        return jax.lax.platform_dependent(
            q, target, cpu=functools.partial(_launch, p, True), default=functools.partial(_launch, p, False)
        )

    @fused.def_vmap
    def _batched(axis_size, in_batched, q, target):
        # Every vmap level lands here: give both arguments the new leading axis and call the kernel
        # again, which flattens all leading axes into its one launch.
        q, target = (x if b else jnp.broadcast_to(x, (axis_size, *x.shape)) for x, b in zip((q, target), in_batched))
        out = fused(q, target)
        return out, jax.tree.map(lambda _: True, out)

    return fused
