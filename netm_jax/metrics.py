"""Per-episode metrics (paper section 4.2) and the one definition of episode success.

Accuracy  = steps with end-effector-to-target distance <= eps / all steps.
Safe rate = steps whose arm-to-obstacle distance is > 0 / all steps.
Success   = within eps for ``success_window`` consecutive steps, and no collision. Where those steps
            lie is the env's ``success_rule`` (docs/readings.md): anywhere in the episode ("hold") or
            its last steps ("hold_to_end").

"Success" is defined here only. The experience filter (GAIL) and the success/failure replay
routing both call :func:`is_success`, so they cannot disagree.
"""

from __future__ import annotations

import jax.numpy as jnp

SUCCESS_WINDOW = 10


def is_success(streak, collision_steps, window: int = SUCCESS_WINDOW):
    """``streak``: consecutive steps within eps, the longest of the episode ("hold") or the one ending
    at the last step ("hold_to_end")."""
    return jnp.logical_and(streak >= window, collision_steps == 0)


def episode_summary(within, collision, reward, window: int = SUCCESS_WINDOW, rule: str = "hold"):
    """Metrics of whole episodes from per-step arrays of shape ``(..., T)``.

    Used to check the running counters the environments keep, and to summarise rollouts.
    """
    within = jnp.asarray(within, bool)
    collision = jnp.asarray(collision, bool)
    steps = within.shape[-1]
    if rule == "hold_to_end":
        held = jnp.all(within[..., steps - window :], axis=-1)
    else:  # some window of ``window`` consecutive steps all within: a sliding sum equal to the window
        c = jnp.cumsum(jnp.pad(within.astype(jnp.int32), [(0, 0)] * (within.ndim - 1) + [(1, 0)]), axis=-1)
        held = jnp.any(c[..., window:] - c[..., :-window] == window, axis=-1)
    return {
        "accuracy": jnp.mean(within, axis=-1),
        "safe_rate": 1.0 - jnp.mean(collision, axis=-1),
        "reward": jnp.sum(jnp.asarray(reward), axis=-1),
        "success": jnp.logical_and(held, ~jnp.any(collision, axis=-1)),
    }
