"""Replay mechanisms, selectable by name. Each is a :class:`ReplayMechanism` of pure functions."""

from __future__ import annotations

import dataclasses

from netm_jax import validation
from netm_jax.replay import uniform
from netm_jax.replay.base import EpisodeEnd, ReplayMechanism

# PER, NTM and NETM arrive with their own issue; the names are reserved so configs can say them.
REPLAYS = ("uniform",)

__all__ = ["ReplayConfig", "make", "REPLAYS", "EpisodeEnd", "ReplayMechanism"]


@dataclasses.dataclass(frozen=True)
class ReplayConfig:
    name: str = "uniform"
    capacity: int = 1_000_000  # Table 1

    def __post_init__(self):
        validation.choice("replay", self.name, REPLAYS)
        validation.number("replay.capacity", self.capacity, 1, None, integer=True)


def make(cfg: ReplayConfig) -> ReplayMechanism:
    return uniform.make(cfg.capacity)
