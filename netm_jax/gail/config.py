"""NETM's expert pipeline settings (``TrainConfig.gail``): one frozen dataclass, validated at construction.

Each default that is ours, not the paper's, says what measured it (``experiments/generator_warm_start.py``,
``docs/netm.md``).
"""

from __future__ import annotations

import dataclasses
from typing import Tuple

from netm_jax import validation
from netm_jax.agents.config import ALGOS

FALLBACKS = ("error", "ntm")


@dataclasses.dataclass(frozen=True)
class DiscConfig:
    hidden: Tuple[int, ...] = (256, 256)
    lr: float = 3e-4
    grad_penalty: float = 0.0  # lambda of the optional gradient penalty; 0 = off (the paper has none)

    def __post_init__(self):
        if len(self.hidden) != 2 or not all(isinstance(h, int) and h > 0 for h in self.hidden):
            raise validation.ConfigError(
                f"gail.disc_hidden={self.hidden!r} must be two positive integers (a three-layer network)"
            )
        validation.number("gail.disc_lr", self.lr, 0.0, None, lo_open=True)
        validation.number("gail.grad_penalty", self.grad_penalty, 0.0, None)


@dataclasses.dataclass(frozen=True)
class GailConfig:
    demos: str = ""  # .npz from `netm-jax demos`; "" = roll the scripted expert at start-up
    # Expert episodes rolled when no demos file is given (the successful ones are kept). Measured:
    # 20 episodes (17 successes, static) clone into a policy that succeeds in 25-35 % of episodes; 200
    # (184) into one that succeeds in 75-85 % (experiments/generator_warm_start.py, CPU).
    demo_episodes: int = 200
    held_out: float = 0.2  # share of the demo episodes kept out of the discriminator's training (>= 1 episode)
    num_envs: int = 16  # the generator's parallel environments
    # The generator's algorithm, whatever the learner's. SAC by default: it learns its own spread,
    # where a DDPG generator explores with the learner's fixed Gaussian noise; in Table 2's grid
    # (ten seeds a cell, experiments/results/table2/) the SAC generator fills M_e in 16 rounds for
    # both algorithms, succeeding in 61 % of its episodes.
    generator_algo: str = "sac"
    generator_episodes: int = 1  # G: generator episodes per round
    generator_updates_per_step: int = 1
    # The generator's actor (and SAC's temperature) stays at its behaviour-cloned values for this
    # many updates while its critic learns D's reward: a random critic's gradient would otherwise
    # undo the warm start (experiments/generator_warm_start.py: released at the learner's
    # step size, success falls from 62-75 % to 0 % in the first round after the release).
    generator_actor_delay: int = 2000
    # The generator's actor step size once released: the learner's. What keeps it from collapsing
    # is the anchor and the temperature below (experiments/generator_warm_start.py, "anchor", dynamic,
    # 16 envs, CPU: without them success falls from 44-56 % to 0 % in the first round after the release,
    # at this rate and at 1e-5).
    generator_actor_lr: float = 1.5e-4
    # Once the actor is released, every generator update is followed by one behaviour-cloning step
    # on a batch of demonstrations at this step size (0 = off), on an Adam state of its own (sharing
    # the actor's would mix the two gradients in one moment estimate): an anchor to the
    # demonstrations, the alternating form of TD3+BC's actor loss (RL term + lambda * BC term), so
    # that a critic fitted to D's still-moving reward cannot walk the generator away from the reach
    # it cloned. Measured (same study, 17 rounds after the release): anchor 1e-3, success 60 % (71 %
    # over the last 10 rounds; the cloned policy, held: 44-56 %); 1e-4, 0.4 %; off, 0 %.
    generator_bc_lr: float = 1e-3
    # SAC generator: its starting temperature. At the learner's 1.0 the entropy bonus (alpha *
    # -log pi, about 5 a step for the cloned policy) outweighs D's reward (0 to 5) and the actor
    # widens its spread first: measured on CPU, log sigma rose from -3.1 to -2.8 in 400 updates
    # even at actor lr 1e-6. (DDPG ignores it.)
    generator_init_alpha: float = 0.01
    disc_steps: int = 10  # D: discriminator steps per round
    batch_size: int = 256  # positives and negatives per discriminator step (each)
    every: int = 10  # K: learner episodes between rounds during training (0 = only the pre-fill)
    prefill: int = 10_000  # transitions in M_e before the learner starts (the paper: 10,000)
    prefill_max_rounds: int = 300  # the pre-fill's budget; then `fallback` decides
    fallback: str = "error"  # pre-fill short of its target: "error" stops, "ntm" warns and trains on what there is
    bc_steps: int = 2000  # behaviour-cloning steps of the generator's actor on the demos before GAIL (0 = none)
    bc_batch_size: int = 256
    bc_lr: float = 1e-3
    disc_hidden: Tuple[int, ...] = (256, 256)
    disc_lr: float = 3e-4
    grad_penalty: float = 0.0  # optional WGAN-GP-style penalty on D (0 = off, as in the paper)
    generator_capacity: int = 100_000
    positive_capacity: int = 50_000

    def __post_init__(self):
        validation.number("gail.demo_episodes", self.demo_episodes, 1, 100_000, integer=True)
        validation.number("gail.held_out", self.held_out, 0.0, 1.0, hi_open=True)
        validation.number("gail.num_envs", self.num_envs, 1, 1 << 16, integer=True)
        validation.choice("gail.generator_algo", self.generator_algo, ALGOS)
        validation.number("gail.generator_episodes", self.generator_episodes, 1, 1000, integer=True)
        validation.number("gail.generator_updates_per_step", self.generator_updates_per_step, 0, 64, integer=True)
        validation.number("gail.generator_actor_delay", self.generator_actor_delay, 0, None, integer=True)
        validation.number("gail.generator_actor_lr", self.generator_actor_lr, 0.0, None, lo_open=True)
        validation.number("gail.generator_bc_lr", self.generator_bc_lr, 0.0, None)
        validation.number("gail.generator_init_alpha", self.generator_init_alpha, 0.0, None, lo_open=True)
        validation.number("gail.disc_steps", self.disc_steps, 0, 100_000, integer=True)
        validation.number("gail.batch_size", self.batch_size, 1, 1 << 16, integer=True)
        validation.number("gail.every", self.every, 0, None, integer=True)
        validation.number("gail.prefill", self.prefill, 0, None, integer=True)
        validation.number("gail.prefill_max_rounds", self.prefill_max_rounds, 1, None, integer=True)
        validation.choice("gail.fallback", self.fallback, FALLBACKS)
        validation.number("gail.bc_steps", self.bc_steps, 0, None, integer=True)
        validation.number("gail.bc_batch_size", self.bc_batch_size, 1, 1 << 16, integer=True)
        validation.number("gail.bc_lr", self.bc_lr, 0.0, None, lo_open=True)
        validation.number("gail.generator_capacity", self.generator_capacity, 1, None, integer=True)
        validation.number("gail.positive_capacity", self.positive_capacity, 1, None, integer=True)
        self.disc_config()  # validates the discriminator's fields

    def disc_config(self) -> DiscConfig:
        return DiscConfig(tuple(self.disc_hidden), self.disc_lr, self.grad_penalty)

    def n_transitions(self, episode_length: int = 100) -> int:
        """Transitions of memory the pipeline allocates (for the up-front memory check): its buffers,
        its generator's episode, and its padded demonstrations (at most ``demo_episodes`` episodes;
        a demos file of more is not counted)."""
        return self.generator_capacity + self.positive_capacity + (self.num_envs + self.demo_episodes) * episode_length
