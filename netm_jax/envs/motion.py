"""How the cubes and the target move: pure functions of a small state and the time step.

Cubes move at constant speed in a random direction and bounce (mirror reflection) off the walls
of their region, so they never leave it. With ``obstacle_layout="around"`` (docs/readings.md) they
also bounce off a sphere of radius ``obstacle_clearance`` around the target that moves with it,
so the target's neighbourhood stays free for the whole episode; a reflection keeps the speed.
The static scenario's target stands still; the dynamic scenario's target follows a per-axis
sinusoid around a random centre, which is smooth (its velocity is continuous) and stays inside
the target box by construction.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from netm_jax.envs.config import EnvConfig

SPAWN_CANDIDATES = 16  # fixed-shape rejection sampling for cube spawn positions


@struct.dataclass
class Motion:
    time: jax.Array  # seconds since reset
    obstacle_pos: jax.Array  # (n_obstacles, 3) cube centres
    obstacle_vel: jax.Array  # (n_obstacles, 3)
    target_centre: jax.Array  # (3,)
    target_amp: jax.Array  # (3,) zero in the static scenario
    target_omega: jax.Array  # (3,) rad/s
    target_phase: jax.Array  # (3,)

    # time[..., None]: a batch of motions (leading axis, as the CPU backend's step_many holds them)
    # broadcasts its times over the three axes as a single motion's scalar time does.
    @property
    def target_pos(self):
        return self.target_centre + self.target_amp * jnp.sin(
            self.target_omega * jnp.asarray(self.time)[..., None] + self.target_phase
        )

    @property
    def target_vel(self):
        return (
            self.target_amp
            * self.target_omega
            * jnp.cos(self.target_omega * jnp.asarray(self.time)[..., None] + self.target_phase)
        )


def _segment_distance(p, a, b):
    ab = b - a
    t = jnp.clip(jnp.sum((p - a) * ab, axis=-1) / jnp.dot(ab, ab), 0.0, 1.0)
    return jnp.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def init_motion(key, cfg: EnvConfig, shoulder, hand, dynamic=None) -> Motion:
    """Random initial target and cubes. ``shoulder`` and ``hand`` (arm at its ready pose) are
    kept ``obstacle_clearance`` away from spawning cubes, as is the target.

    ``dynamic``: None follows ``cfg.scenario``; a (traced) bool chooses per call, so that agents
    of both scenarios can be vmapped together (the same key gives the same episode either way)."""
    k_tc, k_amp, k_om, k_ph, k_obs, k_dir, k_speed = jax.random.split(key, 7)
    t_lo, t_hi = jnp.asarray(cfg.target_low), jnp.asarray(cfg.target_high)
    if dynamic is None:
        dynamic = cfg.scenario == "dynamic"
    if dynamic is False:
        amp = jnp.zeros(3)
        omega = jnp.zeros(3)
        phase = jnp.zeros(3)
    else:
        amp = jax.random.uniform(k_amp, (3,), minval=cfg.target_amplitude[0], maxval=cfg.target_amplitude[1])
        amp = jnp.minimum(amp, 0.5 * (t_hi - t_lo))
        omega = (
            2 * jnp.pi * jax.random.uniform(k_om, (3,), minval=cfg.target_frequency[0], maxval=cfg.target_frequency[1])
        )
        phase = jax.random.uniform(k_ph, (3,), minval=0.0, maxval=2 * jnp.pi)
        if dynamic is not True:  # traced: the static scenario's zeros where it is False
            amp, omega, phase = (jnp.where(dynamic, x, 0.0) for x in (amp, omega, phase))
    centre = jax.random.uniform(k_tc, (3,), minval=t_lo + amp, maxval=t_hi - amp)
    target0 = centre + amp * jnp.sin(phase)

    o_lo, o_hi = jnp.asarray(cfg.obstacle_low), jnp.asarray(cfg.obstacle_high)
    n = cfg.n_obstacles
    cand = jax.random.uniform(k_obs, (n, SPAWN_CANDIDATES, 3), minval=o_lo, maxval=o_hi)
    clear = jnp.minimum(jnp.linalg.norm(cand - target0, axis=-1), _segment_distance(cand, shoulder, hand))
    ok = clear > cfg.obstacle_clearance
    # First candidate that keeps clear; if none does, the last one (rare with these regions).
    pick = jnp.where(jnp.any(ok, axis=1), jnp.argmax(ok, axis=1), SPAWN_CANDIDATES - 1)
    pos = cand[jnp.arange(n), pick]
    direction = jax.random.normal(k_dir, (n, 3))
    direction = direction / jnp.linalg.norm(direction, axis=-1, keepdims=True)
    speed = jax.random.uniform(k_speed, (n, 1), minval=cfg.obstacle_speed[0], maxval=cfg.obstacle_speed[1])
    return Motion(
        time=jnp.zeros(()),
        obstacle_pos=pos,
        obstacle_vel=direction * speed,
        target_centre=centre,
        target_amp=amp,
        target_omega=omega,
        target_phase=phase,
    )


def keep_clear_of(pos, vel, centre, radius):
    """Cubes (..., N, 3) inside the sphere (``centre`` (..., 3), ``radius``) put back on its surface,
    their velocity mirrored about the surface where it points inward (speed unchanged)."""
    rel = pos - centre[..., None, :]
    dist = jnp.linalg.norm(rel, axis=-1, keepdims=True)
    # A cube exactly at the centre (measure zero) leaves along +x rather than dividing by zero.
    normal = jnp.where(dist > 1e-9, rel / jnp.maximum(dist, 1e-9), jnp.asarray([1.0, 0.0, 0.0]))
    inside = dist < radius
    inward = jnp.sum(vel * normal, axis=-1, keepdims=True)
    pos = jnp.where(inside, centre[..., None, :] + normal * radius, pos)
    vel = jnp.where(inside & (inward < 0), vel - 2.0 * inward * normal, vel)
    return pos, vel


def advance(m: Motion, cfg: EnvConfig, dt: float) -> Motion:
    lo, hi = jnp.asarray(cfg.obstacle_low), jnp.asarray(cfg.obstacle_high)
    pos = m.obstacle_pos + m.obstacle_vel * dt
    vel = m.obstacle_vel
    m = m.replace(time=m.time + dt)
    if cfg.obstacle_layout == "around":
        pos, vel = keep_clear_of(pos, vel, m.target_pos, cfg.obstacle_clearance)
    # The region's walls last: where the sphere and a wall disagree (a target near the region's edge),
    # the cube stays in its region.
    above, below = pos > hi, pos < lo
    pos = jnp.where(above, 2 * hi - pos, jnp.where(below, 2 * lo - pos, pos))
    vel = jnp.where(above | below, -vel, vel)
    return m.replace(obstacle_pos=jnp.clip(pos, lo, hi), obstacle_vel=vel)
