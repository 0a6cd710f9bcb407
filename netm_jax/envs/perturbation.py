"""Perturbations of a real arm: sensor noise, actuation delay and execution noise (docs/environment.md).

Pure functions over a small state that the task state carries (``TaskState.perturbation``) only where a
perturbation is on (``EnvConfig.perturbed``); off, that field is None and the step is the unperturbed
one, operation for operation. Both backends call the same functions (envs/task.py), so a perturbed
episode is the same on MJX and on MuJoCo C.

- **Sensor noise** is on what each sensor measures: the arm's position and velocity, the target's, each
  cube's. The observation's relative parts are differences of measurements (``p_t + n_t - (p_e + n_e)``),
  as a controller would form them. Fresh Gaussian noise every step; the reward, the metrics and the cube
  ordering use the true state.
- **Delay**: the action chosen at step t is executed at step t + k; the first k steps execute a zero
  displacement (the arm holds its place).
- **Execution noise**: Gaussian noise on the executed displacement, not clipped to the action box
  (the error is the actuator's, not the policy's); the IK target is still clipped to the workspace.
- **Randomised** (``randomise_perturbations``): each episode draws every size uniformly from 0 to its
  configured value and the delay from 0 to ``action_delay`` steps.

The noise stream is the episode's own key, folded from the reset key, so that the motion's draws (and so
the episode's cubes and target) are those of the unperturbed episode with the same key.
"""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp
from flax import struct

from netm_jax.envs.config import EnvConfig

_STREAM = 0x7E57  # folded into the reset key: the perturbations' stream, apart from the motion's draws
SENSORS = ("arm", "target", "cubes")


@struct.dataclass
class Perturbation:
    key: jax.Array  # the episode's noise stream, split every step
    noise: jax.Array  # (3, 2) this episode's (position, velocity) stds of the arm, target and cubes
    action_noise: jax.Array  # () this episode's execution noise std
    delay: jax.Array  # () int32 this episode's delay in steps
    queue: jax.Array  # (action_delay, 3) actions chosen but not yet executed, oldest first
    executed: jax.Array  # (3,) the displacement executed at the last step (info["executed_action"])


def sizes(cfg: EnvConfig):
    """The configured sizes: ((3, 2) sensor stds, execution std)."""
    noise = jnp.asarray([getattr(cfg, f"noise_{s}") for s in SENSORS], jnp.float32)
    return noise, jnp.asarray(cfg.action_noise, jnp.float32)


def init(cfg: EnvConfig, reset_key) -> Optional[Perturbation]:
    """The episode's perturbation state, or None where ``cfg`` has none."""
    if not cfg.perturbed:
        return None
    key = jax.random.fold_in(reset_key, _STREAM)
    key, k_noise, k_action, k_delay = jax.random.split(key, 4)
    noise, action_noise = sizes(cfg)
    delay = jnp.asarray(cfg.action_delay, jnp.int32)
    if cfg.randomise_perturbations:
        noise = noise * jax.random.uniform(k_noise, noise.shape)
        action_noise = action_noise * jax.random.uniform(k_action, ())
        delay = jax.random.randint(k_delay, (), 0, cfg.action_delay + 1)
    return Perturbation(key, noise, action_noise, delay, jnp.zeros((cfg.action_delay, 3), jnp.float32), jnp.zeros(3))


def execute(cfg: EnvConfig, p: Optional[Perturbation], action):
    """The displacement executed this step for the (clipped) ``action`` chosen now: (executed, state)."""
    if p is None:
        return action, p
    executed = action
    if cfg.action_delay > 0:
        chosen = jnp.concatenate([p.queue, action[None]])  # (action_delay + 1, 3), this step's last
        executed = chosen[cfg.action_delay - p.delay]
        p = p.replace(queue=chosen[1:])
    if cfg.action_noise > 0:
        key, k = jax.random.split(p.key)
        executed = executed + p.action_noise * jax.random.normal(k, (3,))
        p = p.replace(key=key)
    return executed, p.replace(executed=executed)


def sensor_noise(cfg: EnvConfig, p: Optional[Perturbation]):
    """This step's measurement errors: (state, dict of arm_pos, arm_vel, target_pos, target_vel (3,) and
    cube_pos, cube_vel (n_obstacles, 3)), or (None, None) where ``p`` is None."""
    if p is None or not cfg.noisy_sensors:
        return p, None
    n = cfg.n_obstacles
    key, k = jax.random.split(p.key)
    z = jax.random.normal(k, (2 + n, 2, 3))  # arm, target, cubes; position, velocity
    std = jnp.concatenate([p.noise[:2], jnp.broadcast_to(p.noise[2], (n, 2))])
    e = z * std[..., None]
    noise = {
        "arm_pos": e[0, 0],
        "arm_vel": e[0, 1],
        "target_pos": e[1, 0],
        "target_vel": e[1, 1],
        "cube_pos": e[2:, 0],
        "cube_vel": e[2:, 1],
    }
    return p.replace(key=key), noise
