"""The whole training configuration: environment, agent, replay, and the loop's own settings."""

from __future__ import annotations

import dataclasses
from typing import Tuple

from netm_jax import reward_config, validation
from netm_jax.agents.config import AgentConfig
from netm_jax.envs.config import SCENARIOS, EnvConfig
from netm_jax.gail.config import GailConfig
from netm_jax.replay import ReplayConfig

# Bytes of device memory a run may plan for its replay buffers before we refuse up front.
DEFAULT_MEMORY_LIMIT = 16 * 2**30
# Where TrainConfig.debug_nan_* poisons a seed: the env's rewards or observations as stored, the
# episode's critic loss, or the agent's parameters at the episode's end (each a flag of the guard).
DEBUG_NAN_IN = ("reward", "obs", "loss", "params")
CPU_LOOPS = ("host", "jit")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    env: EnvConfig = EnvConfig()
    agent: AgentConfig = AgentConfig()
    replay: ReplayConfig = ReplayConfig()
    gail: GailConfig = GailConfig()  # NETM's expert pipeline (used only with replay "netm")
    episodes: int = 1000  # per seed (Table 2 reports after 1000)
    seeds: int = 3
    seed: int = 0  # seed i of a run uses PRNGKey(seed + i)
    num_envs: int = 1  # parallel environments per agent (the paper: 1)
    updates_per_step: int = 1  # gradient updates per environment step (the paper: 1)
    batch_size: int = 64
    warmup_steps: int = 1000  # random actions and no updates before this many env steps
    chunk_episodes: int = 10  # episodes per jitted chunk; the host loop runs between chunks
    # How the cpu backend trains (the mjx backend has one way): "host" steps MuJoCo C from Python,
    # eight jitted calls a step around it (cpu_loop.run_host); "jit" runs each chunk as one program like
    # the mjx backend's, MuJoCo C's physics reached through a callback (envs/callback_env.py). "jit"
    # trains 1.78x faster at one agent and 1.37x at eight on a 2-core EPYC (benchmarks/results/cpu_vs_sb3/),
    # takes num_envs > 1, and takes the IK's kinematics from the hinge chain in JAX, not MuJoCo C; it
    # compiles two or three programs a run, which JAX's cache does not keep (docs/training.md).
    cpu_loop: str = "host"
    checkpoint_every: int = 100  # episodes between checkpoints (taken at the next chunk boundary)
    keep_checkpoints: int = 3
    memory_limit_bytes: int = DEFAULT_MEMORY_LIMIT
    # Testing the numerical guard: from episode ``debug_nan_episode`` (1-based) on, seed
    # ``debug_nan_seed``'s ``debug_nan_in`` (one of DEBUG_NAN_IN) is NaN. -1 (the default) disables it.
    debug_nan_seed: int = -1
    debug_nan_episode: int = -1
    debug_nan_in: str = "reward"
    # Both scenarios in one program: the seeds split into len(scenario_sweep) equal groups (outer;
    # PER's alpha sweep nests inside), group g running scenario_sweep[g] in place of env.scenario,
    # each group meeting the same seeds. NETM's groups each get their scenario's demonstrations and
    # generator (rolled at start-up: no gail.demos file, which holds one scenario's).
    scenario_sweep: Tuple[str, ...] = ()
    # Reward constants per group (innermost of the sweeps): each entry sets some of
    # reward_config.SWEEPABLE over env.reward's, e.g. ({}, {"c3": 0.0}) for GSR whole and without its
    # velocity term. The groups share one program; each env carries its group's constants.
    reward_sweep: Tuple[dict, ...] = ()

    def __post_init__(self):
        validation.number("episodes", self.episodes, 1, None, integer=True)
        validation.number("seeds", self.seeds, 1, 4096, integer=True)
        validation.number("seed", self.seed, 0, 2**31 - 1, integer=True)
        validation.number("num_envs", self.num_envs, 1, 1 << 20, integer=True)
        validation.number("updates_per_step", self.updates_per_step, 0, 1024, integer=True)
        validation.number("batch_size", self.batch_size, 1, self.replay.capacity, integer=True)
        validation.number("warmup_steps", self.warmup_steps, 0, None, integer=True)
        validation.number("chunk_episodes", self.chunk_episodes, 1, None, integer=True)
        validation.number("checkpoint_every", self.checkpoint_every, 1, None, integer=True)
        validation.number("keep_checkpoints", self.keep_checkpoints, 1, 1000, integer=True)
        validation.choice("cpu_loop", self.cpu_loop, CPU_LOOPS)
        validation.choice("debug_nan_in", self.debug_nan_in, DEBUG_NAN_IN)
        if self.env.backend == "cpu" and self.cpu_loop == "host" and self.num_envs != 1:
            raise validation.ConfigError(
                f"num_envs={self.num_envs}: the cpu backend's host loop runs one environment per agent (set "
                "cpu_loop='jit', or backend 'mjx')"
            )
        object.__setattr__(self, "scenario_sweep", tuple(self.scenario_sweep))  # JSON gives a list
        for i, sc in enumerate(self.scenario_sweep):
            validation.choice(f"scenario_sweep[{i}]", sc, SCENARIOS)
        if not isinstance(self.reward_sweep, (list, tuple)):
            raise validation.ConfigError(
                f"reward_sweep must be a list of mappings (one per group), got {type(self.reward_sweep).__name__}"
            )
        object.__setattr__(
            self,
            "reward_sweep",
            tuple(
                reward_config.check_values(self.env.reward, v, f"reward_sweep[{i}]")
                for i, v in enumerate(self.reward_sweep)
            ),
        )
        if self.reward_sweep and self.replay.name == "netm":
            raise validation.ConfigError(
                "reward_sweep is not supported with replay 'netm' (its GAIL generator scores with one reward); "
                "run each reward as its own run"
            )
        if self.scenario_sweep and self.replay.name == "netm" and self.gail.demos:
            raise validation.ConfigError(
                f"gail.demos={self.gail.demos!r} holds one scenario's demonstrations; with scenario_sweep leave it "
                "empty "
                "(each scenario's are rolled at start-up)"
            )
        if self.seeds % self.groups():
            raise validation.ConfigError(
                f"seeds={self.seeds} must be a multiple of the {self.groups()} groups of scenario_sweep x "
                "replay.alpha_per_sweep x reward_sweep "
                "(one group of seeds each)"
            )
        if self.replay.name == "netm" and self.gail.prefill > self.replay.expert_capacity:
            raise validation.ConfigError(
                f"gail.prefill={self.gail.prefill} is over replay.expert_capacity={self.replay.expert_capacity}: M_e "
                "cannot hold it"
            )
        need = self.replay_bytes()
        if need > self.memory_limit_bytes:
            raise validation.ConfigError(
                f"replay.capacity={self.replay.capacity} needs {need / 2**30:.1f} GiB for {self.seeds} seeds, "
                f"over memory_limit_bytes={self.memory_limit_bytes} ({self.memory_limit_bytes / 2**30:.1f} GiB); "
                "lower the capacity or the seeds, or raise the limit"
            )

    def replay_allocated(self) -> ReplayConfig:
        """The replay as allocated: each buffer (uniform's and PER's, NTM's success and failure pools) holds at
        most the transitions the run stores, ``episodes x episode_length x num_envs``, since slots past that
        would only ever hold zeros. The results are bitwise those of the configured capacity: a ring buffer
        that never fills writes the same slots, and a sum-tree over fewer leaves is the left subtree of the
        larger one, whose other nodes are zero (tests/test_replay_cap.py). A resumed run's buffers are
        resized to its new length (netm_jax/replay/resize.py)."""
        storable = self.episodes * self.env.episode_length * self.num_envs
        return dataclasses.replace(self.replay, capacity=min(self.replay.capacity, storable))

    def replay_bytes(self) -> int:
        """Bytes of every replay structure's transitions (float32 obs, action, reward, next obs, terminal), as
        ``replay.ring_buffer.nbytes`` counts them (a test checks), without JAX: every config checks it."""
        per_transition = 4 * (2 * self.env.observation_size + self.env.action_size + 2)
        n = self.replay_allocated().n_transitions(self.num_envs, self.env.episode_length)
        if self.replay.name == "netm":
            n += self.gail.n_transitions(self.env.episode_length)
        return self.seeds * n * per_transition

    def groups(self) -> int:
        """Groups of seeds that differ in the scenario, PER's alpha or reward constants (the sweeps); 1 otherwise."""
        return (
            max(1, len(self.scenario_sweep)) * max(1, len(self.replay.alpha_per_sweep)) * max(1, len(self.reward_sweep))
        )

    def per_group(self) -> int:
        return self.seeds // self.groups()

    def group_labels(self) -> list:
        """What each group of seeds runs, in seed order: [{"scenario": ..., "alpha_per": ..., "reward": {...}}]
        (the last two only under their sweeps; "reward" holds the group's changes to env.reward)."""
        scenarios = self.scenario_sweep or (self.env.scenario,)
        alphas = self.replay.alpha_per_sweep or (None,)
        changes = self.reward_sweep or (None,)
        return [
            {"scenario": sc, **({} if a is None else {"alpha_per": a}), **({} if rw is None else {"reward": dict(rw)})}
            for sc in scenarios
            for a in alphas
            for rw in changes
        ]

    def replace(self, **changes) -> "TrainConfig":
        return dataclasses.replace(self, **changes)
