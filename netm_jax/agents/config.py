"""Agent hyperparameters; defaults from the paper's Table 1 where it gives them."""

from __future__ import annotations

import dataclasses
from typing import Optional, Tuple

from netm_jax import validation

ALGOS = ("ddpg", "sac")


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    algo: str = "sac"
    actor_lr: float = 1.5e-4
    critic_lr: float = 1.5e-3
    gamma: float = 0.99
    tau: float = 0.001  # soft (Polyak) target update rate
    hidden: Tuple[int, ...] = (256, 256)  # not in the paper; the common choice for both algorithms
    # DDPG: Gaussian exploration noise, as a fraction of the action box's half-width. The paper gives none;
    # 0.1 is CleanRL's and TD3's N(0, 0.1 max action) (docs/readings.md).
    exploration_noise: float = 0.1
    # SAC: learned temperature with target entropy -|A| (in the normalised action space [-1, 1]^3), or
    # target_entropy where set (nats). A reaching task that wants a sharper policy than -|A| allows drives alpha up
    # for as long as it trains; a lower target slows the climb (docs/performance.md, time to solve).
    alpha_lr: float = 3e-4
    init_alpha: float = 1.0
    target_entropy: Optional[float] = None
    # SAC: whether the critic's target carries the entropy term, y = r + gamma (Q' - alpha log pi'), as in the
    # SAC paper, SB3 and brax; False drops it (jaxrl's backup_entropy): with a negative target, log pi' > 0
    # and the term costs alpha |H| every step, which at alpha ~ 1 outweighs this task's rewards.
    backup_entropy: bool = True
    log_std_min: float = -5.0
    log_std_max: float = 2.0

    def __post_init__(self):
        validation.choice("algo", self.algo, ALGOS)
        for f in ("actor_lr", "critic_lr", "alpha_lr", "init_alpha"):
            validation.number(f"agent.{f}", getattr(self, f), 0.0, None, lo_open=True)
        validation.number("agent.gamma", self.gamma, 0.0, 1.0)
        validation.number("agent.tau", self.tau, 0.0, 1.0, lo_open=True)
        validation.number("agent.exploration_noise", self.exploration_noise, 0.0, None)
        if self.target_entropy is not None:  # its upper bound, |A| log 2, needs |A|: sac.init checks it
            validation.number("agent.target_entropy", self.target_entropy)
        if not isinstance(self.backup_entropy, bool):
            raise validation.ConfigError(f"agent.backup_entropy={self.backup_entropy!r} must be true or false")
        if not self.hidden or not all(isinstance(h, int) and h > 0 for h in self.hidden):
            raise validation.ConfigError(
                f"agent.hidden={self.hidden!r} must be a non-empty sequence of positive integers"
            )
        if not self.log_std_min < self.log_std_max:
            raise validation.ConfigError("agent.log_std_min must be below agent.log_std_max")
