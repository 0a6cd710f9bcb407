"""The rewards' constants (:class:`RewardConfig`) and their checks, without JAX: a command line or a
config file reads them before any program is built. The reward functions are in netm_jax/rewards.py."""

from __future__ import annotations

import dataclasses
import types

from netm_jax import validation

REWARDS = ("osr", "gsr")
# Rewards registered from outside the package (netm_jax.rewards.register): their names, which the config accepts.
REGISTERED: list = []


def reward_names() -> tuple:
    return REWARDS + tuple(REGISTERED)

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
        validation.choice("reward", self.name, reward_names())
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
