"""The obstacle distances' golden-section search as one GPU kernel (``EnvConfig.distances="kernel"``).

With the IK as a kernel (``ik_kernel``), the distances are two thirds of the kinematic env step on an
H100: 41 of 61 us at 48 environments, in about 30 kernels of 1.2-1.8 us, because XLA splits the
unrolled search's 24 iterations into several fusions (``benchmarks/results/step_profile_h100.md``).
Here each GPU thread takes one (environment, capsule, box) pair and runs
``distance.golden_section`` in registers: the same code as the XLA path, on the pair's nine
numbers (the segment's start and direction in the box's frame, the box's half extents), which
XLA computes and packs in a fusion or two before the launch. The capsule radius and the pair
mask are applied after, as XLA ops. Batched by ``kernel_launch.one_launch``: however many vmaps
surround the step, one launch over all their pairs.

On a CPU the kernel runs in Pallas's interpreter (the tests); the default ``"search"`` is the XLA
path everywhere. Pallas's Triton backend is deprecated from JAX 0.11 (``ik_kernel``'s note).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pl_triton

from netm_jax.envs import distance, kernel_launch

BLOCK = 128  # pairs a kernel instance takes: one per GPU thread, four warps
IN_ROWS = 16  # l0 (3), lseg (3), half (3), padded to a power of two (Triton's block shapes)


def _kernel(x_ref, o_ref):
    x = [x_ref[r, :] for r in range(9)]
    d, _ = distance.golden_section(tuple(x[0:3]), tuple(x[3:6]), tuple(x[6:9]))
    o_ref[0, :] = d


def _launch(interpret: bool, l0, lseg, half):
    """One pallas_call over every pair in the arrays' leading dimensions (all (..., 3), one shape)."""
    lead = l0.shape[:-1]
    n = math.prod(lead)
    x = jnp.concatenate([v.reshape(n, 3) for v in (l0, lseg, half)], axis=-1).astype(jnp.float32).T
    block = min(BLOCK, max(16, 1 << max(0, (n - 1).bit_length())))
    cols = -(-n // block) * block
    # Padding is zeros: a zero-length segment at a zero-sized box's centre, a finite distance, dropped.
    x = jnp.pad(x, ((0, IN_ROWS - 9), (0, cols - n)))
    out = pl.pallas_call(
        _kernel,
        out_shape=jax.ShapeDtypeStruct((1, cols), jnp.float32),
        grid=(cols // block,),
        in_specs=[pl.BlockSpec((IN_ROWS, block), lambda i: (0, i))],
        out_specs=pl.BlockSpec((1, block), lambda i: (0, i)),
        interpret=interpret,
        compiler_params=pl_triton.CompilerParams(num_warps=max(1, block // 32)),  # Triton: a thread a pair
        name="netm_distances",
    )(x)
    return out[0, :n].reshape(lead).astype(l0.dtype)


@functools.lru_cache(maxsize=None)
def build(interpret: bool | None = None):
    """``f(l0, lseg, half) -> distances``: arrays (..., 3) of one shape to (...), the search as one
    kernel (``interpret`` as ``kernel_launch.one_launch``'s; a TPU host gets a ``ConfigError``
    naming ``env.distances``)."""
    return kernel_launch.one_launch(_launch, "distances", "search", interpret)
