"""Fixed-count loops inside the environment: unrolled on an accelerator, a loop on a CPU.

The IK's iterations and the distance search's are fixed counts. On a GPU each iteration of a
while loop costs kernel launches, and unrolled they fuse with their neighbours, so they are
unrolled there. On a CPU a loop costs nothing per iteration, while an unrolled body is compiled
once per copy: XLA's CPU backend took about 10 s to compile the unrolled distance search alone,
most of a small CPU training run's time and of the test suite's. Both forms run the same
arithmetic (tests/test_distance.py checks the two against a dense scan).
"""

from __future__ import annotations

from typing import Any, Callable

import jax


def unrolled() -> bool:
    """Whether :func:`repeat` unrolls: decided when the calling function is traced, from the default
    backend (a function traced for the CPU and run elsewhere keeps its loops)."""
    return jax.default_backend() != "cpu"


def repeat(n: int, body: Callable[[Any], Any], carry: Any) -> Any:
    """``body`` applied ``n`` times to ``carry``: a Python loop (unrolled) on a GPU or TPU, a
    ``lax.fori_loop`` on a CPU."""
    if unrolled():
        for _ in range(n):
            carry = body(carry)
        return carry
    return jax.lax.fori_loop(0, n, lambda _, c: body(c), carry)
