"""How the env's Pallas kernels (``ik_kernel``, ``distance_kernel``) meet JAX: one launch however
many vmaps surround them, and the right lowering for the platform.

- ``jax.custom_batching.custom_vmap``: every vmap level (envs, seeds, lockstep runs) lands in the
  batching rule, which gives the arguments the new leading axis and calls the kernel again; the
  kernel flattens all leading axes into the columns of its one launch. Pallas's own batching rule
  would add a grid axis per vmap instead.
- The platform: on a GPU host only the compiled Triton kernel is traced (tracing both branches of
  a platform choice traces the kernel's body twice, seconds of every program's start-up). On a CPU
  host the choice is made when lowered (``lax.platform_dependent``): lowered for the CPU, Pallas's
  interpreter (the tests); lowered for "cuda" (``benchmarks/program_size.py --platform cuda``), the
  Triton kernel and nothing of the interpreter.
"""

from __future__ import annotations

import functools
from typing import Callable

import jax

from netm_jax.validation import ConfigError


def one_launch(launch: Callable, field: str, fallback: str, interpret: bool | None = None) -> Callable:
    """``f(*arrays)`` = ``launch(interpret, *arrays)``, batched as one launch. ``interpret``: None =
    the compiled kernel on a GPU host, by platform on a CPU host (above); True/False force it. With
    ``interpret=None`` on a backend that is neither (a TPU), a ``ConfigError`` naming
    ``env.<field>`` and its ``fallback`` value, instead of a failure deep inside the first step's
    lowering (Pallas's Triton lowering serves GPUs only)."""
    backend = jax.default_backend()
    if interpret is None and backend not in ("cpu", "gpu"):
        raise ConfigError(f"env.{field}='kernel' runs on a GPU (a Triton kernel) or on the CPU (Pallas's interpreter); "
                          f"this host's JAX backend is {backend!r}: use env.{field}={fallback!r}")  # fmt: skip

    @jax.custom_batching.custom_vmap
    def fused(*args):
        if interpret is not None:
            return launch(interpret, *args)
        if backend != "cpu":
            return launch(False, *args)
        return jax.lax.platform_dependent(*args, cpu=functools.partial(launch, True), default=functools.partial(launch, False))

    @fused.def_vmap
    def _batched(axis_size, in_batched, *args):
        args = [x if b else jax.numpy.broadcast_to(x, (axis_size, *x.shape)) for x, b in zip(args, in_batched)]
        out = fused(*args)
        return out, jax.tree.map(lambda _: True, out)

    return fused
