"""Roll a policy through whole episodes of the MJX env: vmapped over episodes, scanned over steps."""

from __future__ import annotations

import jax


def rollout(env, policy, key, n_episodes: int, keep_path: bool = False, **reset_kwargs):
    """Returns (final per-episode metrics, per-step trajectory dict), leading axis = episode.

    ``policy(obs) -> action`` must be pure JAX. ``reset_kwargs`` go to every episode's
    ``env.reset`` (a sweep's group: ``dynamic``, ``reward_values``; see
    ``netm_jax.train.reset_kwargs_of``); none: the env's own scenario and reward. The trajectory holds
    reward, within, collision,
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

        start = env.reset(k, **reset_kwargs)
        final, traj = jax.lax.scan(body, start, None, length=length)
        return final.metrics, traj

    return jax.vmap(episode)(jax.random.split(key, n_episodes))
