"""The paper's two rewards, OSR and GSR (section 3.2), with the signs its text lost restored (docs/paper.md).

Both are pure functions of one step's quantities, so they are shared by the MJX and CPU
backends and can be unit-tested by hand. Each returns ``(reward, terms)``; ``terms`` holds every
term on its own (already signed as it enters the sum) so a user can plot them.

    OSR: r = -c1 dT^2 - Ro,   Ro = c2 (phi / max(dO, floor) - 1) if dO <= phi else 0
    GSR: r = -c1 dT^2 - c3 |v_e - v_t|^2 - c2 (1 / (1 + dO))^n - c2_local Ro' + R1 + R2
         R1 = +tau if dT shrank this step, -tau if it grew, 0 if equal
         R2 = +delta if dT <= eps
         Ro' = OSR's local repulsion with unit weight (phi / max(dO, floor) - 1 within phi)

dO is the signed arm-to-obstacle distance (negative inside a cube). GSR uses it as written
(``gsr_distance="signed"``; "clipped" takes max(dO, 0)); OSR's formula divides by zero at contact
and changes sign inside, so it floors dO at ``distance_floor`` (docs/readings.md).

``c2_local`` is ours, not the paper's (default 0: the paper's GSR). Outside a cube GSR's global
term is weak near contact (15 x 0.18 = 2.7 a step at 5 mm against OSR's 15 within 0.1 m), and
OSR has no arrival bonus: ``c2_local`` adds OSR's steep local term to GSR, and GSR with
``c2 = c3 = tau = 0`` and ``c2_local = 15`` is exactly OSR plus GSR's arrival bonus R2.
"""

from __future__ import annotations

import jax.numpy as jnp

from netm_jax.reward_config import (
    GSR_DISTANCES,
    REGISTERED,
    REWARDS,
    SWEEPABLE,
    RewardConfig,
    changed_constants,
    check_values,
    parse_constant,
    replace_constants,
    with_values,
)

__all__ = [
    "GSR_DISTANCES",
    "REWARDS",
    "SWEEPABLE",
    "RewardConfig",
    "changed_constants",
    "check_values",
    "parse_constant",
    "replace_constants",
    "with_values",
    "osr",
    "gsr",
    "reward",
    "local_repulsion",
    "register",
    "TERMS",
]

# Every reward's term dict holds these keys (zeros where a reward has no such term).
TERMS = ("attraction", "velocity", "repulsion", "progress", "arrival")
_EXTRA = {}  # name -> fn(cfg, d_target, d_target_prev, d_obstacle, ee_vel, target_vel) -> (reward, terms)


def register(name: str, fn) -> None:
    """A reward of your own under ``name`` (``RewardConfig(name=...)``, ``--reward`` in Python configs):
    ``fn(cfg, d_target, d_target_prev, d_obstacle, ee_vel, target_vel) -> (reward, terms)``, pure JAX, the
    ``terms`` a dict over some of :data:`TERMS` (docs/extending.md). Both backends then score it."""
    if name in REWARDS:
        raise ValueError(f"reward {name!r} is built in; register another name")
    _EXTRA[name] = fn
    if name not in REGISTERED:
        REGISTERED.append(name)


def local_repulsion(cfg: RewardConfig, weight, d_obstacle):
    """OSR's repulsion, signed: -weight (phi / max(dO, floor) - 1) inside phi of an obstacle, else 0."""
    d = jnp.maximum(d_obstacle, cfg.distance_floor)
    return jnp.where(d_obstacle <= cfg.phi, -weight * (cfg.phi / d - 1.0), 0.0)


def osr(cfg: RewardConfig, d_target, d_obstacle):
    """Original safety reward: attraction to the target, repulsion inside phi of an obstacle."""
    attraction = -cfg.c1 * d_target**2
    repulsion = local_repulsion(cfg, cfg.c2, d_obstacle)
    terms = {"attraction": attraction, "repulsion": repulsion}
    return attraction + repulsion, terms


def gsr(cfg: RewardConfig, d_target, d_target_prev, d_obstacle, ee_vel, target_vel):
    """Generalised safety reward: velocity matching, global repulsion, progress and arrival bonuses;
    with ``c2_local`` > 0 also OSR's local repulsion (summed into the ``repulsion`` term)."""
    attraction = -cfg.c1 * d_target**2
    velocity = -cfg.c3 * jnp.sum((ee_vel - target_vel) ** 2, axis=-1)
    d = d_obstacle if cfg.gsr_distance == "signed" else jnp.maximum(d_obstacle, 0.0)
    repulsion = -cfg.c2 * (1.0 / (1.0 + d)) ** cfg.n
    if not (
        isinstance(cfg.c2_local, (int, float)) and cfg.c2_local == 0
    ):  # a compiled-in 0: the paper's GSR, no extra ops
        repulsion = repulsion + local_repulsion(cfg, cfg.c2_local, d_obstacle)
    progress = cfg.tau * jnp.sign(d_target_prev - d_target)
    arrival = jnp.where(d_target <= cfg.eps, cfg.delta, 0.0)
    terms = {
        "attraction": attraction,
        "velocity": velocity,
        "repulsion": repulsion,
        "progress": progress,
        "arrival": arrival,
    }
    return attraction + velocity + repulsion + progress + arrival, terms


def reward(cfg: RewardConfig, d_target, d_target_prev, d_obstacle, ee_vel, target_vel):
    """Dispatch on ``cfg.name``; the term dict always holds all five GSR keys (zeros where unused),
    so both rewards give the same pytree structure and can be vmapped or logged together."""
    if cfg.name == "osr":
        r, terms = osr(cfg, d_target, d_obstacle)
    elif cfg.name == "gsr":
        r, terms = gsr(cfg, d_target, d_target_prev, d_obstacle, ee_vel, target_vel)
    else:
        r, terms = _EXTRA[cfg.name](cfg, d_target, d_target_prev, d_obstacle, ee_vel, target_vel)
        unknown = sorted(set(terms) - set(TERMS))
        if unknown:
            raise ValueError(f"reward {cfg.name!r} returns terms {unknown}; a reward's terms are some of {TERMS}")
    zero = jnp.zeros_like(r)
    full = {k: jnp.asarray(terms.get(k, zero), r.dtype) for k in TERMS}
    return r, full
