"""Fixed-count loops inside the environment: unrolled on an accelerator, a loop on a CPU.

The IK's iterations and the distance search's are fixed counts. On a GPU each iteration of a
while loop costs kernel launches, and unrolled they fuse with their neighbours, so they are
unrolled there. On a CPU a loop costs nothing per iteration, while an unrolled body is compiled
once per copy: XLA's CPU backend took about 10 s to compile the unrolled distance search alone,
most of a small CPU training run's time and of the test suite's. Both forms run the same
arithmetic (tests/test_distance.py checks the two against a dense scan).

The environment variable ``NETM_ENV_LOOPS`` overrides the choice: ``unroll`` or ``keep`` on any
backend (unset or ``auto``: by the backend, as above). It is for measuring the trade on a GPU:
unrolled, the loops are a third of a lockstep grid's program (``benchmarks/program_size.py``), and
its compile is the grid's critical path; kept, each iteration costs a loop's launches, unless XLA
records the loop into a CUDA graph (``--xla_gpu_enable_command_buffer`` with ``WHILE``).
"""

from __future__ import annotations

import os
from typing import Any, Callable

import jax

CHOICES = ("auto", "unroll", "keep")


def unrolled() -> bool:
    """Whether :func:`repeat` unrolls: decided when the calling function is traced, from
    ``NETM_ENV_LOOPS`` or else the default backend (a function traced for the CPU and run
    elsewhere keeps its loops)."""
    choice = os.environ.get("NETM_ENV_LOOPS", "auto") or "auto"
    if choice not in CHOICES:
        from netm_jax.validation import ConfigError

        raise ConfigError(f"NETM_ENV_LOOPS={choice!r}: expected one of {', '.join(CHOICES)} (unset: auto)")
    return jax.default_backend() != "cpu" if choice == "auto" else choice == "unroll"


def repeat(n: int, body: Callable[[Any], Any], carry: Any) -> Any:
    """``body`` applied ``n`` times to ``carry``: a Python loop (unrolled) on a GPU or TPU, a
    ``lax.fori_loop`` on a CPU."""
    if unrolled():
        for _ in range(n):
            carry = body(carry)
        return carry
    return jax.lax.fori_loop(0, n, lambda _, c: body(c), carry)
