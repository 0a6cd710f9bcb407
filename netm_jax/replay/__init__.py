"""Replay mechanisms, selectable by name. Each is a :class:`ReplayMechanism` of pure functions.

- ``uniform``: one ring buffer (the paper's "original DRL").
- ``per``: proportional prioritised replay over a sum-tree.
- ``ntm``: episode cache routed to success / failure pools, sampled by a learned pool weight.
- ``netm``: NTM plus the expert pool M_e (filled by the GAIL pipeline; until then it is empty
  and NETM samples as NTM, which the run says in its log).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Tuple

from netm_jax import validation

if TYPE_CHECKING:
    from netm_jax.replay.base import ReplayMechanism

REPLAYS = ("uniform", "per", "ntm", "netm")
# Mechanisms registered from outside the package (register below): name -> make(cfg, num_envs, episode_length).
_EXTRA = {}
# Where NTM's and NETM's learned pool weights start (docs/readings.md): "uniform", alpha = softmax(f_w(x))
# (equal weights at the start, the paper's formula); "size", alpha proportional to pool size x exp(f_w(x))
# (uniform replay over every stored transition at the start).
POOL_PRIORS = ("uniform", "size")

__all__ = ["ReplayConfig", "make", "REPLAYS", "EpisodeEnd", "ReplayMechanism"]


def register(name: str, make_fn) -> None:
    """A replay mechanism of your own under ``name`` (``ReplayConfig(name=...)``): ``make_fn(cfg, num_envs,
    episode_length) -> ReplayMechanism`` (replay/base.py's five pure functions; docs/extending.md)."""
    if name in REPLAYS:
        raise ValueError(f"replay {name!r} is built in; register another name")
    _EXTRA[name] = make_fn


def replay_names() -> tuple:
    return REPLAYS + tuple(_EXTRA)


def __getattr__(name):
    # The mechanisms need JAX; ReplayConfig does not, so a command line can read it without JAX.
    if name in ("EpisodeEnd", "ReplayMechanism"):
        from netm_jax.replay import base

        return getattr(base, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclasses.dataclass(frozen=True)
class ReplayConfig:
    name: str = "uniform"
    capacity: int = 1_000_000  # Table 1: the buffer (uniform, PER) or each of the success/failure pools
    expert_capacity: int = 10_000  # Table 1: M_e
    alpha_per: float = 0.6  # PER priority exponent; the paper sweeps it
    # PER: a sweep of alpha_per as one program: the seeds split into equal groups, one per value (nested
    # in TrainConfig.scenario_sweep's), each meeting the same seeds (TrainConfig.group_labels).
    alpha_per_sweep: Tuple[float, ...] = ()
    beta: float = 0.4  # PER importance exponent at the start, annealed linearly to 1
    per_eps: float = 1e-6  # PER: priority = |TD error| + per_eps
    weight_lr: float = 1e-3  # NTM/NETM pool-weight network (ours)
    weight_hidden: int = 16
    baseline_decay: float = 0.9  # running baseline of the episode return (REINFORCE)
    # NTM/NETM: fixed pool proportions instead of the learned ones (an ablation); () = learned.
    # Order: (success, failure) for NTM, (expert, success, failure) for NETM; normalised to sum 1.
    pool_weights: Tuple[float, ...] = ()
    pool_prior: str = "uniform"

    def __post_init__(self):
        validation.choice("replay", self.name, replay_names())
        validation.choice("replay.pool_prior", self.pool_prior, POOL_PRIORS)
        if self.pool_prior != "uniform" and (self.name not in ("ntm", "netm") or self.pool_weights):
            raise validation.ConfigError(
                f"replay.pool_prior={self.pool_prior!r} sets where learned pool weights start: it needs replay ntm or "
                "netm and no replay.pool_weights"
            )
        validation.number("replay.capacity", self.capacity, 1, None, integer=True)
        validation.number("replay.expert_capacity", self.expert_capacity, 1, None, integer=True)
        validation.number("replay.alpha_per", self.alpha_per, 0.0, 1.0)
        validation.number("replay.beta", self.beta, 0.0, 1.0)
        validation.number("replay.per_eps", self.per_eps, 0.0, None, lo_open=True)
        validation.number("replay.weight_lr", self.weight_lr, 0.0, None, lo_open=True)
        validation.number("replay.weight_hidden", self.weight_hidden, 1, 4096, integer=True)
        validation.number("replay.baseline_decay", self.baseline_decay, 0.0, 1.0, hi_open=True)
        object.__setattr__(self, "pool_weights", tuple(self.pool_weights))  # JSON gives a list
        object.__setattr__(self, "alpha_per_sweep", tuple(self.alpha_per_sweep))
        if self.alpha_per_sweep and self.name != "per":
            raise validation.ConfigError(f"replay.alpha_per_sweep is for per, not {self.name!r}; leave it empty")
        for i, a in enumerate(self.alpha_per_sweep):
            validation.number(f"replay.alpha_per_sweep[{i}]", a, 0.0, 1.0)
        if self.pool_weights:
            want = {"ntm": 2, "netm": 3}.get(self.name)
            if want is None:
                raise validation.ConfigError(
                    f"replay.pool_weights is for ntm and netm, not {self.name!r}; leave it empty"
                )
            if len(self.pool_weights) != want:
                order = "(success, failure)" if want == 2 else "(expert, success, failure)"
                raise validation.ConfigError(
                    f"replay.pool_weights must hold {want} numbers {order} for {self.name}, got "
                    f"{len(self.pool_weights)}"
                )
            for i, w in enumerate(self.pool_weights):
                validation.number(f"replay.pool_weights[{i}]", w, 0.0, None)
            if sum(self.pool_weights) <= 0:
                raise validation.ConfigError("replay.pool_weights must not all be 0")

    def n_transitions(self, num_envs: int = 1, episode_length: int = 100) -> int:
        """Transitions of memory the mechanism allocates (for the up-front memory check)."""
        if self.name in ("uniform", "per"):
            return self.capacity
        cache = num_envs * episode_length
        return 2 * self.capacity + cache + (self.expert_capacity if self.name == "netm" else 0)


def make(
    cfg: ReplayConfig,
    num_envs: int = 1,
    episode_length: int = 100,
    total_samples: int = 1,
    group_size: int = 1,
    group_alphas=(),
) -> "ReplayMechanism":
    """``group_alphas``: under a sweep, each group's PER alpha in seed order (TrainConfig.group_labels),
    groups of ``group_size`` agents; () = ``cfg.alpha_per`` for every agent."""
    from netm_jax.replay import ntm, per, uniform

    if cfg.name in _EXTRA:
        return _EXTRA[cfg.name](cfg, num_envs, episode_length)
    if cfg.name == "uniform":
        return uniform.make(cfg.capacity)
    if cfg.name == "per":
        return per.make(cfg.capacity, cfg.alpha_per, cfg.beta, cfg.per_eps, total_samples, group_alphas, group_size)
    mech, _ = ntm.make(
        cfg.capacity,
        num_envs,
        episode_length,
        cfg.name == "netm",
        cfg.expert_capacity,
        cfg.weight_lr,
        cfg.weight_hidden,
        cfg.baseline_decay,
        cfg.pool_weights or None,
        cfg.pool_prior,
    )
    return mech
