"""Roll a policy through whole episodes of the MJX env: vmapped over episodes, scanned over steps."""

from __future__ import annotations

import jax


def rollout(env, policy, key, n_episodes: int, keep_path: bool = False, dynamic=None, reward_values=None):
    """Returns (final per-episode metrics, per-step trajectory dict), leading axis = episode.

    ``policy(obs) -> action`` must be pure JAX. ``dynamic``: the scenario's flag for every episode
    (None: the env's own scenario); ``reward_values``: its reward constants (a reward sweep's
    group's; None: the env's config). The trajectory holds reward, within, collision,
    and with ``keep_path`` the end-effector and target positions (for plots).
    """
    length = env.cfg.episode_length

    def episode(k):
        def body(state, _):
            state = env.step(state, policy(state.obs))
            out = {"reward": state.reward, "within": state.metrics["within"], "collision": state.metrics["collision"]}
            if keep_path:
                t = state.pipeline_state.task
                out.update(ee_pos=t.ee_pos, target_pos=t.motion.target_pos, obstacle_pos=t.motion.obstacle_pos)
            return state, out

        extra = {k2: v for k2, v in (("dynamic", dynamic), ("reward_values", reward_values)) if v is not None}
        start = env.reset(k, **extra)  # only what is set: an env of another kind need not take them
        final, traj = jax.lax.scan(body, start, None, length=length)
        return final.metrics, traj

    return jax.vmap(episode)(jax.random.split(key, n_episodes))
