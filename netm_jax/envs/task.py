"""The task logic both backends share: action handling, observation, reward, metrics.

A backend supplies only kinematics (end-effector pose and Jacobians for given joints) and the
arm's motion (servo physics or setting joints directly). Everything the agent sees or is scored
on is computed here from those, by the same pure JAX functions on MJX and on MuJoCo C, so the two
backends can be held to each other.
"""

from __future__ import annotations

from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from netm_jax import metrics as metrics_lib
from netm_jax import rewards
from netm_jax.envs import distance, motion
from netm_jax.envs import perturbation as perturbation_lib
from netm_jax.envs.config import EnvConfig
from netm_jax.envs.scene import Scene


@struct.dataclass
class TaskState:
    motion: motion.Motion
    q_cmd: jax.Array  # (7,) joint targets of the last IK solve
    ee_pos: jax.Array
    ee_vel: jax.Array
    d_target: jax.Array  # end-effector-to-target distance after the last step
    step: jax.Array  # int32 steps taken this episode
    within_steps: jax.Array  # int32 steps within eps (accuracy numerator)
    collision_steps: jax.Array  # int32 steps with distance <= 0
    within_streak: jax.Array  # int32 consecutive steps within eps, ending now
    best_streak: jax.Array  # int32 the longest such run this episode (success_rule="hold")
    reward_sum: jax.Array
    # This env's reward constants where its group of a reward sweep sets them (a dict of a few
    # scalars, rewards.SWEEPABLE); None otherwise: the config's, compiled in.
    reward_values: Optional[dict] = None
    # Sensor noise and actuation delay where the config has them (envs/perturbation.py); None otherwise.
    perturbation: Optional[perturbation_lib.Perturbation] = None


class Constants(NamedTuple):
    """Scene arrays the jitted task functions close over."""

    capsule_radius: jax.Array
    capsule_half_length: jax.Array
    box_half: jax.Array
    table_centre: jax.Array
    table_rot: jax.Array
    pair_mask: jax.Array
    q_rest: jax.Array
    q_low: jax.Array
    q_high: jax.Array
    rot_des: jax.Array
    shoulder: jax.Array
    hand: jax.Array


def constants(scene: Scene) -> Constants:
    m = scene.model
    import mujoco

    d = mujoco.MjData(m)
    d.qpos[:] = scene.ready_pose
    mujoco.mj_kinematics(m, d)
    table = scene.box_geoms[-1]

    def f32(x):
        return jnp.asarray(np.asarray(x), jnp.float32)

    return Constants(
        capsule_radius=f32(scene.capsule_radius),
        capsule_half_length=f32(scene.capsule_half_length),
        box_half=f32(scene.box_half),
        table_centre=f32(d.geom_xpos[table]),
        table_rot=f32(d.geom_xmat[table].reshape(3, 3)),
        pair_mask=jnp.asarray(scene.pair_mask),
        q_rest=f32(scene.ready_pose),
        q_low=f32(scene.joint_low),
        q_high=f32(scene.joint_high),
        rot_des=f32(scene.ee_rot_ready),
        shoulder=f32(d.xpos[m.jnt_bodyid[1]]),
        hand=f32(scene.ee_pos_ready),
    )


def clean_action(cfg: EnvConfig, action):
    """Clip to the action box; NaN/inf components become 0. Returns (action, invalid flag)."""
    action = jnp.asarray(action, jnp.float32)
    finite = jnp.isfinite(action)
    invalid = ~jnp.all(finite)
    action = jnp.clip(jnp.where(finite, action, 0.0), jnp.asarray(cfg.action_low), jnp.asarray(cfg.action_high))
    return action, invalid


def begin_step(cfg: EnvConfig, task: TaskState, action):
    """The chosen action cleaned (:func:`clean_action`), then delayed and perturbed where the config says
    (envs/perturbation.py): (task, the displacement executed this step, invalid flag)."""
    action, invalid = clean_action(cfg, action)
    executed, p = perturbation_lib.execute(cfg, task.perturbation, action)
    return task.replace(perturbation=p), executed, invalid


def ik_target(cfg: EnvConfig, ee_pos, action):
    return jnp.clip(ee_pos + action, jnp.asarray(cfg.workspace_low), jnp.asarray(cfg.workspace_high))


def arm_distances(c: Constants, m: motion.Motion, capsule_xpos, capsule_xmat):
    """All (capsule, box) signed distances; boxes are the cubes then the table."""
    p0, p1 = distance.capsule_endpoints(capsule_xpos, capsule_xmat, c.capsule_half_length)
    centres = jnp.concatenate([m.obstacle_pos, c.table_centre[None]], axis=0)
    n = m.obstacle_pos.shape[-2]
    rots = jnp.concatenate([jnp.broadcast_to(jnp.eye(3), (n, 3, 3)), c.table_rot[None]], axis=0)
    return distance.arm_obstacle_distances(p0, p1, c.capsule_radius, centres, rots, c.box_half, c.pair_mask)


def observe(cfg: EnvConfig, m: motion.Motion, ee_pos, ee_vel, per_obstacle, noise=None):
    """[p_e, v_e, p_t - p_e, v_t - v_e, cube positions rel. p_e, cube velocities rel. v_e].

    Cubes are ordered nearest-to-the-arm first (by their true distances); the first ``cfg.n_observed``
    are kept. ``noise`` (envs/perturbation.py's ``sensor_noise``), where given, is added to each
    sensor's measurement before the differences are formed.
    """
    order = jnp.argsort(per_obstacle)[: cfg.n_observed]
    p_e, v_e, p_t, v_t = ee_pos, ee_vel, m.target_pos, m.target_vel
    p_c, v_c = m.obstacle_pos, m.obstacle_vel
    if noise is not None:
        p_e, v_e = p_e + noise["arm_pos"], v_e + noise["arm_vel"]
        p_t, v_t = p_t + noise["target_pos"], v_t + noise["target_vel"]
        p_c, v_c = p_c + noise["cube_pos"], v_c + noise["cube_vel"]
    rel_pos = (p_c[order] - p_e).reshape(-1)
    rel_vel = (v_c[order] - v_e).reshape(-1)
    return jnp.concatenate([p_e, v_e, p_t - p_e, v_t - v_e, rel_pos, rel_vel])


def initial_task(
    cfg: EnvConfig,
    c: Constants,
    m: motion.Motion,
    q,
    ee_pos,
    capsule_xpos,
    capsule_xmat,
    reward_values=None,
    reset_key=None,
):
    """``reset_key``: the reset's key, from which a perturbed config's noise stream is folded (envs/perturbation.py)."""
    if cfg.perturbed and reset_key is None:
        raise ValueError("a perturbed environment's initial_task needs the reset key")
    pair = arm_distances(c, m, capsule_xpos, capsule_xmat)
    zero_i = jnp.zeros((), jnp.int32)
    task = TaskState(
        motion=m,
        q_cmd=jnp.asarray(q, jnp.float32),
        ee_pos=jnp.asarray(ee_pos, jnp.float32),
        ee_vel=jnp.zeros(3),
        d_target=jnp.linalg.norm(m.target_pos - ee_pos),
        step=zero_i,
        within_steps=zero_i,
        collision_steps=zero_i,
        within_streak=zero_i,
        best_streak=zero_i,
        reward_sum=jnp.zeros(()),
        reward_values=None if not reward_values else {k: jnp.asarray(v, jnp.float32) for k, v in reward_values.items()},
        perturbation=perturbation_lib.init(cfg, reset_key),
    )
    p, noise = perturbation_lib.sensor_noise(cfg, task.perturbation)
    task = task.replace(perturbation=p)
    obs = observe(cfg, m, task.ee_pos, task.ee_vel, jnp.min(pair[:, : cfg.n_obstacles], axis=0), noise)
    reward_cfg = rewards.with_values(cfg.reward, task.reward_values)
    return (
        task,
        obs,
        _info(
            pair,
            rewards.reward(reward_cfg, task.d_target, task.d_target, jnp.min(pair), task.ee_vel, m.target_vel)[1],
            False,
            task.perturbation,
        ),
    )


def _info(pair, terms, invalid, p=None):
    d_min, cap, box = distance.closest(pair)
    info = {
        "reward_terms": terms,
        "min_distance": d_min,
        "closest_capsule": cap,
        "closest_obstacle": box,  # 0 to n_obstacles - 1 the cubes, n_obstacles the table
        "invalid_action": jnp.asarray(invalid),
    }
    if p is not None:
        info["executed_action"] = p.executed
    return info


def finish_step(
    cfg: EnvConfig,
    c: Constants,
    task: TaskState,
    m_new: motion.Motion,
    q_cmd,
    ee_pos,
    capsule_xpos,
    capsule_xmat,
    invalid,
):
    """Score the step the backend has just simulated: returns (task, obs, reward, done, metrics, info)."""
    ee_pos = jnp.asarray(ee_pos, jnp.float32)
    ee_vel = (ee_pos - task.ee_pos) / cfg.ctrl_dt
    with jax.named_scope("distances"):  # named scopes label the compiled kernels (benchmarks/step_profile.py)
        pair = arm_distances(c, m_new, capsule_xpos, capsule_xmat)
    d_obstacle = jnp.min(pair)
    d_target = jnp.linalg.norm(m_new.target_pos - ee_pos)
    r, terms = rewards.reward(
        rewards.with_values(cfg.reward, task.reward_values),
        d_target,
        task.d_target,
        d_obstacle,
        ee_vel,
        m_new.target_vel,
    )
    within = d_target <= cfg.reward.eps
    collision = d_obstacle <= 0.0
    one = jnp.ones((), jnp.int32)
    streak = jnp.where(within, task.within_streak + one, 0)
    task = TaskState(
        motion=m_new,
        q_cmd=jnp.asarray(q_cmd, jnp.float32),
        ee_pos=ee_pos,
        ee_vel=ee_vel,
        d_target=d_target,
        step=task.step + one,
        within_steps=task.within_steps + within.astype(jnp.int32),
        collision_steps=task.collision_steps + collision.astype(jnp.int32),
        within_streak=streak,
        best_streak=jnp.maximum(task.best_streak, streak),
        reward_sum=task.reward_sum + r,
        reward_values=task.reward_values,
        perturbation=task.perturbation,
    )
    p, noise = perturbation_lib.sensor_noise(cfg, task.perturbation)
    task = task.replace(perturbation=p)
    obs = observe(cfg, m_new, ee_pos, ee_vel, jnp.min(pair[:, : cfg.n_obstacles], axis=0), noise)
    done = (task.step >= cfg.episode_length).astype(jnp.float32)
    steps = task.step.astype(jnp.float32)
    step_metrics = {
        "distance_target": d_target,
        "distance_obstacle": d_obstacle,
        "within": within.astype(jnp.float32),
        "collision": collision.astype(jnp.float32),
        "accuracy": task.within_steps / steps,
        "safe_rate": 1.0 - task.collision_steps / steps,
        "episode_reward": task.reward_sum,
        "success": metrics_lib.is_success(
            task.best_streak if cfg.success_rule == "hold" else task.within_streak,
            task.collision_steps,
            cfg.success_window,
        ).astype(jnp.float32),
    }
    return task, obs, r, done, step_metrics, _info(pair, terms, invalid, task.perturbation)


def zero_metrics():
    z = jnp.zeros(())
    return {
        k: z
        for k in (
            "distance_target",
            "distance_obstacle",
            "within",
            "collision",
            "accuracy",
            "safe_rate",
            "episode_reward",
            "success",
        )
    }
