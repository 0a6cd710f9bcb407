"""Per-episode metrics (paper section 4.2) and the one definition of episode success.

Accuracy  = steps with end-effector-to-target distance <= eps / all steps.
Safe rate = steps whose arm-to-obstacle distance is > 0 / all steps.
Success   = within eps on each of the episode's last ``success_window`` steps, and no collision.

"Success" is defined here only. The experience filter (GAIL) and the success/failure replay
routing both call :func:`is_success`, so they cannot disagree.
"""

from __future__ import annotations

import jax.numpy as jnp

SUCCESS_WINDOW = 10


def is_success(within_streak, collision_steps, window: int = SUCCESS_WINDOW):
    """``within_streak``: consecutive steps within eps ending at the last step."""
    return jnp.logical_and(within_streak >= window, collision_steps == 0)


def episode_summary(within, collision, reward, window: int = SUCCESS_WINDOW):
    """Metrics of whole episodes from per-step arrays of shape ``(..., T)``.

    Used to check the running counters the environments keep, and to summarise rollouts.
    """
    within = jnp.asarray(within, bool)
    collision = jnp.asarray(collision, bool)
    steps = within.shape[-1]
    tail = jnp.all(within[..., steps - window :], axis=-1)
    return {
        "accuracy": jnp.mean(within, axis=-1),
        "safe_rate": 1.0 - jnp.mean(collision, axis=-1),
        "reward": jnp.sum(jnp.asarray(reward), axis=-1),
        "success": jnp.logical_and(tail, ~jnp.any(collision, axis=-1)),
    }
