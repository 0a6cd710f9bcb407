"""Spreading the seeds' vmapped program over several devices (one mesh axis, ``"seeds"``).

Every agent of a run is independent, so the seeds split across devices with no communication:
:func:`vmap_seeds` is ``jax.vmap`` wrapped in ``jax.shard_map`` over a 1-D mesh, each device
running the same vmapped program on its own block of seeds. With one device it is plain
``jax.vmap`` (the single-device program, unchanged). Results equal the one-device run's up to
float rounding, not bitwise: XLA compiles a different program for each per-device batch, which
rounds differently (tests/test_sharding.py, 4 forced CPU devices; docs/scaling.md).

    mesh = sharding.seed_mesh(seeds=6, devices=None)    # all local devices that divide 6
    run = jax.jit(sharding.vmap_seeds(step, mesh, in_axes=(0, None)))

One host only, for now: docs/scaling.md says what several hosts (``jax.distributed``) still need.
"""

from __future__ import annotations

from typing import Optional

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from netm_jax.validation import ConfigError

AXIS = "seeds"


def divisors(n: int):
    return [d for d in range(1, n + 1) if n % d == 0]


def resolve_devices(seeds: int, devices: Optional[int], available: Optional[int] = None) -> int:
    """How many devices a run of ``seeds`` uses. ``None`` or 0: as many of the available ones as
    divide the seeds evenly (the largest such count); an explicit count must divide the seeds
    and be at most what is there."""
    available = len(jax.devices()) if available is None else available
    if devices is None or devices == 0:
        return max(d for d in divisors(seeds) if d <= available)
    if not isinstance(devices, int) or isinstance(devices, bool) or devices < 0:
        raise ConfigError(f"devices={devices!r}: expected a whole number >= 0 (0 = all available)")
    if devices > available:
        raise ConfigError(
            f"devices={devices}: only {available} {jax.default_backend()} device(s) here (allowed 0..{available})"
        )
    if seeds % devices:
        ok = [d for d in divisors(seeds) if d <= available]
        raise ConfigError(
            f"devices={devices} does not divide seeds={seeds}: each device runs an equal block of seeds; "
            f"choose one of {ok}"
        )
    return devices


def seed_mesh(seeds: int, devices: Optional[int] = None) -> Optional[Mesh]:
    """A 1-D mesh over the devices a run uses, or ``None`` for a single device."""
    n = resolve_devices(seeds, devices)
    return None if n == 1 else Mesh(np.asarray(jax.devices()[:n]), (AXIS,))


def vmap_seeds(fn, mesh: Optional[Mesh], in_axes=0):
    """``jax.vmap(fn, in_axes)`` with the mapped axis (the seeds) split over ``mesh``: arguments
    mapped on axis 0 are sharded on it, unmapped ones (``None``) replicated, every output sharded.
    Only axis 0 or ``None`` is supported (a pytree prefix, as ``vmap``'s)."""
    mapped = jax.vmap(fn, in_axes=in_axes)
    if mesh is None:
        return mapped

    def spec(a):
        return PartitionSpec(AXIS) if a == 0 else PartitionSpec()

    in_specs = tuple(spec(a) for a in in_axes) if isinstance(in_axes, tuple) else spec(in_axes)
    return jax.shard_map(mapped, mesh=mesh, in_specs=in_specs, out_specs=PartitionSpec(AXIS), check_vma=False)


def jit_chunk(run, mesh: Optional[Mesh] = None, compiler_options: Optional[dict] = None):
    """``run(state, n) -> (state, out)`` for every seed at once: vmapped over the seeds (split over
    ``mesh``), jitted with ``n`` static and the state donated (so the replay buffers are updated in
    place rather than copied each call); ``compiler_options``: XLA's, for this program alone."""
    return jax.jit(
        lambda ts, n: vmap_seeds(lambda t: run(t, n), mesh)(ts),
        static_argnums=1,
        donate_argnums=0,
        compiler_options=compiler_options,
    )


def place(tree, mesh: Optional[Mesh]):
    """Put a seeds-leading pytree (a restored checkpoint, say) on the mesh, split over the seeds."""
    if mesh is None:
        return tree
    return jax.device_put(tree, NamedSharding(mesh, PartitionSpec(AXIS)))
