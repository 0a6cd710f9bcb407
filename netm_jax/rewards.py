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

import dataclasses
import types

import jax.numpy as jnp

from netm_jax import validation

REWARDS = ("osr", "gsr")
GSR_DISTANCES = ("signed", "clipped")
# The constants a sweep may set per group of seeds (TrainConfig.reward_sweep). They enter the
# reward and nothing else, so groups that differ only in them can share one program, their values
# carried in each env's state. eps (what "within" and accuracy mean) and distance_floor stay per
# run; phi (the local repulsion's range) may vary, each group checked against the floor.
SWEEPABLE = ("c1", "c2", "c3", "n", "tau", "delta", "c2_local", "phi")


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Reward constants; defaults are the paper's Table 1 where it gives them.

    ``c3`` and ``phi`` are not in the paper: c3 = 10 makes a 0.2 m/s velocity mismatch cost
    0.4 per step, comparable to c1 dT^2 at dT = eps (0.625); phi = 0.1 m is the local repulsion
    range (two cube half-sizes; docs/readings.md). ``distance_floor`` keeps OSR's phi / dO finite at
    contact and inside a cube, where the formula would divide by zero or change sign.
    ``c2_local`` (GSR only, ours): the weight of OSR's local repulsion added to GSR's global one.
    """

    name: str = "osr"
    c1: float = 250.0
    c2: float = 15.0
    c3: float = 10.0
    n: float = 35.0
    tau: float = 0.2
    delta: float = 4.0
    eps: float = 0.05
    phi: float = 0.1
    distance_floor: float = 0.01
    c2_local: float = 0.0
    gsr_distance: str = "signed"

    def __post_init__(self):
        validation.choice("reward", self.name, REWARDS)
        validation.choice("reward.gsr_distance", self.gsr_distance, GSR_DISTANCES)
        for field in ("c1", "c2", "c3", "tau", "delta", "c2_local"):
            validation.number(f"reward.{field}", getattr(self, field), 0.0, None)
        if self.name == "osr" and self.c2_local != 0:
            raise validation.ConfigError(
                f"reward.c2_local={self.c2_local} applies to reward 'gsr' only (OSR's local repulsion weight is "
                "reward.c2)"
            )
        if self.name == "osr" and self.gsr_distance != "signed":
            raise validation.ConfigError(
                f"reward.gsr_distance={self.gsr_distance!r} applies to reward 'gsr' only (OSR floors the distance at "
                "reward.distance_floor)"
            )
        validation.number("reward.n", self.n, 0.0, None, lo_open=True)
        validation.number("reward.eps", self.eps, 0.0, None, lo_open=True)
        validation.number("reward.phi", self.phi, 0.0, None, lo_open=True)
        validation.number("reward.distance_floor", self.distance_floor, 0.0, None, lo_open=True)
        if self.distance_floor > self.phi:
            raise validation.ConfigError(
                f"reward.phi={self.phi} is below reward.distance_floor={self.distance_floor}: "
                f"allowed phi >= the floor (the local repulsion's range must hold it)"
            )


def with_values(cfg: RewardConfig, values=None):
    """``cfg`` with some of its :data:`SWEEPABLE` constants replaced by ``values`` (floats or traced
    arrays, one env's group's): what the reward functions read. None or empty: ``cfg`` itself, so
    a run without a sweep compiles its constants in."""
    if not values:
        return cfg
    return types.SimpleNamespace(**{**dataclasses.asdict(cfg), **values})


def check_values(cfg: RewardConfig, values, where: str) -> dict:
    """``values`` as a dict of floats after checking its keys (:data:`SWEEPABLE`) and that ``cfg``
    with them is valid; errors name ``where`` (e.g. ``reward_sweep[2]``)."""
    if not isinstance(values, dict):
        raise validation.ConfigError(f"{where} must be a mapping of reward constants, got {type(values).__name__}")
    for k in values:
        if k not in SWEEPABLE:
            raise validation.ConfigError(f"{where}: {k!r} cannot vary within a run; allowed: {', '.join(SWEEPABLE)}")
    replace_constants(cfg, values, where)  # the group's whole config valid (phi against the floor, ...)
    return {k: float(v) for k, v in values.items()}


def parse_constant(text: str):
    """``KEY=NUMBER`` (a command line's reward constant) -> (key, float); the key is checked by
    :func:`replace_constants`. Raises ValueError with the text in the message (argparse types do)."""
    key, sep, value = text.partition("=")
    try:
        if not (sep and key):
            raise ValueError
        return key, float(value)
    except ValueError:
        raise ValueError(f"{text!r} is not KEY=NUMBER (e.g. phi=0.05)") from None


def replace_constants(cfg: RewardConfig, changes: dict, where: str) -> RewardConfig:
    """``cfg`` with the constants ``changes`` (any field but the name), checked; errors name ``where``."""
    fields = {f.name for f in dataclasses.fields(RewardConfig)} - {"name"}
    unknown = sorted(set(changes) - fields)
    if unknown:
        raise validation.ConfigError(
            f"{where}: unknown reward constant(s) {', '.join(unknown)}; allowed: {', '.join(sorted(fields))}"
        )
    try:
        return dataclasses.replace(cfg, **changes)
    except validation.ConfigError as err:
        raise validation.ConfigError(f"{where}: {err}") from None


def changed_constants(cfg_dict: dict) -> dict:
    """The constants of a saved reward config (``config_io.to_dict``) that differ from the defaults."""
    default = dataclasses.asdict(RewardConfig(name=cfg_dict.get("name", "osr")))
    return {k: v for k, v in cfg_dict.items() if k != "name" and k in default and v != default[k]}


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
    else:
        r, terms = gsr(cfg, d_target, d_target_prev, d_obstacle, ee_vel, target_vel)
    zero = jnp.zeros_like(r)
    full = {k: terms.get(k, zero) for k in ("attraction", "velocity", "repulsion", "progress", "arrival")}
    return r, full
