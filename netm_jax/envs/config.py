"""Environment configuration: one frozen dataclass, validated at construction.

Every constant of the task lives here (reward constants in :class:`RewardConfig`), with the
paper's value where it gives one and our choice, explained in docs/environment.md, where not.
"""

from __future__ import annotations

import dataclasses
from typing import Optional, Tuple

from netm_jax import validation
from netm_jax.reward_config import RewardConfig

SCENARIOS = ("static", "dynamic")
BACKENDS = ("mjx", "cpu")
DYNAMICS = ("physics", "kinematic")
OBSTACLE_OBS = ("all", "nearest")
FK = ("chain", "kernel", "mjx")
# Where the cubes may go (docs/readings.md): "around" keeps them obstacle_clearance from the target all
# episode (they bounce off a sphere that moves with it); "through" keeps that clearance at reset only.
OBSTACLE_LAYOUTS = ("around", "through")
# Which episode succeeds (docs/readings.md): "hold", success_window consecutive steps within eps at any
# point; "hold_to_end", the episode's last success_window steps. Both need no collision step.
SUCCESS_RULES = ("hold", "hold_to_end")
MAX_OBSTACLES = 5
# The fields of the perturbations (envs/perturbation.py): off at their defaults.
PERTURBATIONS = ("noise_arm", "noise_target", "noise_cubes", "action_noise", "action_delay", "randomise_perturbations")

Vec3 = Tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    scenario: str = "static"
    backend: str = "mjx"
    dynamics: str = "physics"
    obstacle_obs: str = "all"
    reward: RewardConfig = RewardConfig()
    episode_length: int = 100
    ctrl_dt: float = 0.05
    success_window: int = 10
    success_rule: str = "hold"
    # Action: end-effector displacement per step (m), a box.
    action_low: Vec3 = (-0.1, -0.1, -0.1)
    action_high: Vec3 = (0.1, 0.1, 0.1)
    # The IK target is clipped to this box (m, robot base frame; table top at z = 0).
    workspace_low: Vec3 = (0.15, -0.45, 0.05)
    workspace_high: Vec3 = (0.75, 0.45, 0.75)
    # Targets are drawn (and in "dynamic" move) inside this box, well inside the reachable space.
    target_low: Vec3 = (0.3, -0.3, 0.15)
    target_high: Vec3 = (0.65, 0.3, 0.55)
    target_amplitude: Tuple[float, float] = (0.03, 0.12)  # per-axis sinusoid amplitude (m)
    target_frequency: Tuple[float, float] = (0.05, 0.2)  # per-axis frequency (Hz)
    # Cubes move at constant speed and bounce off the walls of this region (their centres stay in it).
    obstacle_low: Vec3 = (0.35, -0.5, 0.05)
    obstacle_high: Vec3 = (0.8, 0.5, 0.6)
    obstacle_speed: Tuple[float, float] = (0.02, 0.08)  # m/s
    obstacle_clearance: float = 0.25  # initial cubes keep this far from the target and the arm's ready pose (m)
    obstacle_layout: str = "around"
    n_obstacles: int = 3  # cubes in the scene (1 to 5; the paper's three)
    # The nearest cubes the observation holds; None: obstacle_obs's ("all": every cube, "nearest": one).
    # A policy trained on three cubes meets four or five with observed_obstacles=3 (the same layout).
    observed_obstacles: Optional[int] = None
    # Perturbations of a real arm (docs/environment.md, envs/perturbation.py), all off by default.
    # Gaussian sensor noise, (position std m, velocity std m/s), on the arm's, the target's and the cubes'
    # measured state; white, drawn again every step.
    noise_arm: Tuple[float, float] = (0.0, 0.0)
    noise_target: Tuple[float, float] = (0.0, 0.0)
    noise_cubes: Tuple[float, float] = (0.0, 0.0)
    action_noise: float = 0.0  # std (m) of the executed displacement's error, per axis
    action_delay: int = 0  # control steps between an action and its execution
    # Domain randomisation: each episode draws every perturbation's size uniformly from 0 to its value
    # above (the delay from 0 to action_delay steps); off: every episode has the sizes above.
    randomise_perturbations: bool = False
    # Damped-least-squares IK.
    ik_iterations: int = 4
    ik_damping: float = 0.03
    ik_rest_gain: float = 0.05
    ik_orientation_gain: float = 0.3
    ik_max_step: float = 0.5  # rad per iteration
    # MJX backend's forward kinematics in the IK (and, in kinematic dynamics, the step's frames):
    # "mjx" is mjx.kinematics, the default everywhere. "chain" unrolls the arm's hinge chain
    # (envs/chain_fk.py): half the step's compile time on a CPU (what the tests use it for), but 2.8x
    # the kernels a step on an H100, where the protocol is launch-bound. "kernel": the IK's iterations,
    # and in kinematic dynamics the step's frames, as one Pallas kernel (envs/ik_kernel.py), the fast
    # path on a GPU (docs/performance.md); on a CPU it runs in Pallas's interpreter, slow to compile.
    fk: str = "mjx"
    contacts: bool = False
    scene_path: Optional[str] = None

    def __post_init__(self):
        validation.choice("scenario", self.scenario, SCENARIOS)
        validation.choice("backend", self.backend, BACKENDS)
        validation.choice("dynamics", self.dynamics, DYNAMICS)
        validation.choice("obstacle_obs", self.obstacle_obs, OBSTACLE_OBS)
        validation.choice("fk", self.fk, FK)
        validation.choice("obstacle_layout", self.obstacle_layout, OBSTACLE_LAYOUTS)
        validation.choice("success_rule", self.success_rule, SUCCESS_RULES)
        if not isinstance(self.reward, RewardConfig):
            raise validation.ConfigError(f"reward must be a RewardConfig, got {type(self.reward).__name__}")
        validation.number("episode_length", self.episode_length, 1, 100000, integer=True)
        validation.number("ctrl_dt", self.ctrl_dt, 0.0, 1.0, lo_open=True)
        validation.number("success_window", self.success_window, 1, self.episode_length, integer=True)
        for name in ("action", "workspace", "target", "obstacle"):
            validation.box(f"{name}_low/{name}_high", getattr(self, f"{name}_low"), getattr(self, f"{name}_high"))
        for name in ("target_amplitude", "target_frequency", "obstacle_speed"):
            lo, hi = getattr(self, name)
            validation.number(f"{name}[0]", lo, 0.0, None)
            validation.number(f"{name}[1]", hi, lo, None)
        validation.number("obstacle_clearance", self.obstacle_clearance, 0.0, 1.0)
        validation.number("n_obstacles", self.n_obstacles, 1, MAX_OBSTACLES, integer=True)
        if self.observed_obstacles is not None:
            validation.number("observed_obstacles", self.observed_obstacles, 1, self.n_obstacles, integer=True)
            if self.obstacle_obs == "nearest" and self.observed_obstacles != 1:
                raise validation.ConfigError(
                    f"observed_obstacles={self.observed_obstacles} contradicts obstacle_obs='nearest' (one cube); "
                    "use obstacle_obs='all' with it"
                )
        for name in ("noise_arm", "noise_target", "noise_cubes"):
            value = getattr(self, name)
            if not isinstance(value, (tuple, list)) or len(value) != 2:
                raise validation.ConfigError(f"{name}={value!r} must be two numbers (position std, velocity std)")
            validation.number(f"{name}[0]", value[0], 0.0, 1.0)
            validation.number(f"{name}[1]", value[1], 0.0, 10.0)
        validation.number("action_noise", self.action_noise, 0.0, 1.0)
        validation.number("action_delay", self.action_delay, 0, 50, integer=True)
        if not isinstance(self.randomise_perturbations, bool):
            raise validation.ConfigError(
                f"randomise_perturbations={self.randomise_perturbations!r} must be true or false"
            )
        validation.number("ik_iterations", self.ik_iterations, 1, 100, integer=True)
        validation.number("ik_damping", self.ik_damping, 0.0, None, lo_open=True)
        validation.number("ik_rest_gain", self.ik_rest_gain, 0.0, 1.0)
        validation.number("ik_orientation_gain", self.ik_orientation_gain, 0.0, 1.0)
        validation.number("ik_max_step", self.ik_max_step, 0.0, None, lo_open=True)
        for i in range(3):
            if not (self.workspace_low[i] <= self.target_low[i] and self.target_high[i] <= self.workspace_high[i]):
                raise validation.ConfigError(
                    f"target_low/target_high must lie inside workspace_low/workspace_high (axis {i})"
                )

    @property
    def action_size(self) -> int:
        return 3

    @property
    def n_observed(self) -> int:
        """The number of cubes in the observation (the nearest first)."""
        if self.observed_obstacles is not None:
            return self.observed_obstacles
        return self.n_obstacles if self.obstacle_obs == "all" else 1

    @property
    def noisy_sensors(self) -> bool:
        return bool(any(self.noise_arm) or any(self.noise_target) or any(self.noise_cubes))

    @property
    def perturbed(self) -> bool:
        """Whether any perturbation is on (envs/perturbation.py); off, the step is the unperturbed one."""
        return self.noisy_sensors or bool(self.action_noise) or self.action_delay > 0

    @property
    def observation_size(self) -> int:
        return 12 + 6 * self.n_observed

    @property
    def observation_layout(self) -> Tuple[Tuple[str, int, int], ...]:
        """(name, first index, size) of each part of the observation (envs/task.py's ``observe``), in metres
        and metres per second, robot base frame; cube i is the i-th nearest to the arm at that step."""
        cubes = self.n_observed
        names = ["ee_pos", "ee_vel", "target_minus_ee_pos", "target_minus_ee_vel"]
        names += [f"cube{i}_minus_ee_pos" for i in range(cubes)] + [f"cube{i}_minus_ee_vel" for i in range(cubes)]
        return tuple((name, 3 * i, 3) for i, name in enumerate(names))

    def replace(self, **changes) -> "EnvConfig":
        return dataclasses.replace(self, **changes)


class SizesFromConfig:
    """An environment's ``observation_size`` and ``action_size`` (brax's ``Env`` interface), read from
    its ``cfg``, an :class:`EnvConfig`: every backend (MJX, MuJoCo C, the callback env) shares them."""

    cfg: EnvConfig

    @property
    def observation_size(self) -> int:
        return self.cfg.observation_size

    @property
    def action_size(self) -> int:
        return self.cfg.action_size
