"""The CPU backend: MuJoCo C physics and kinematics, the same task logic as MJX.

Functional like the MJX backend (``reset(key) -> State``, ``step(state, action) -> State``, no
hidden episode state): each step loads the state's joints into one scratch ``MjData``, so any
number of states can be stepped in any order. The IK arithmetic, motion, distances, rewards and
observations are the shared jitted functions of :mod:`netm_jax.envs.task`; only the Jacobians
and the physics come from MuJoCo C. Tests use this backend; it is also what the Gymnasium wrapper
drives.
"""

from __future__ import annotations

import netm_jax.envs.quiet_mjx  # noqa: F401, I001 (before brax and mujoco.mjx)

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State
from flax import struct

from netm_jax.envs import ik, motion, task
from netm_jax.envs.config import EnvConfig, SizesFromConfig
from netm_jax.envs.mjx_env import substeps
from netm_jax.envs.scene import load_scene


@struct.dataclass
class CpuPandaState:
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    task: task.TaskState


class PandaCpuEnv(SizesFromConfig):
    backend = "cpu"

    def __init__(self, cfg: EnvConfig):
        self.cfg = cfg
        self.scene = load_scene(cfg.scene_path, cfg.contacts, cfg.n_obstacles)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.n_substeps = substeps(cfg, self.model.opt.timestep)
        self.consts = task.constants(self.scene)
        c = self.consts
        self._init_motion = jax.jit(lambda key, dynamic: motion.init_motion(key, cfg, c.shoulder, c.hand, dynamic))
        self._initial = jax.jit(functools.partial(task.initial_task, cfg, c))
        # The step's jitted parts take a batch of states (leading axis), so that the training loop's
        # agents step with one call of each, not one per agent: a call's dispatch costs more than
        # its arithmetic on a CPU. A single state is a batch of one.
        self._prepare = jax.jit(jax.vmap(self._prepare_impl))
        # The Jacobians from the joint frames inside the jitted update: in NumPy between the MuJoCo
        # calls (np.cross, once per state and iteration) a step took 1.1-1.5x as long on a 2-core
        # CPU, at 1 to 8 states.
        self._dls = jax.jit(
            jax.vmap(
                lambda q, ee, rot, xaxis, xanchor, target: ik.dls_update(
                    q,
                    ee,
                    rot,
                    *ik.hinge_jacobian(xaxis, xanchor, ee),
                    target,
                    c.rot_des,
                    c.q_rest,
                    c.q_low,
                    c.q_high,
                    cfg,
                )
            )
        )
        self._finish = jax.jit(jax.vmap(functools.partial(task.finish_step, cfg, c)))

    def _prepare_impl(self, t: task.TaskState, action):
        t, action, invalid = task.begin_step(self.cfg, t, action)
        m_new = motion.advance(t.motion, self.cfg, self.cfg.ctrl_dt)
        # The target's position inside the jitted part: as an eager property outside it, it cost
        # about 0.5 ms a step (four dispatched jax ops) on a 2-core CPU, a fifth of the step.
        return t, task.ik_target(self.cfg, t.ee_pos, action), m_new, m_new.target_pos, invalid

    def reset(self, rng, dynamic=None, reward_values=None) -> State:
        """``dynamic``: None = the config's scenario; a bool chooses this episode's.
        ``reward_values``: as the MJX backend's (a reward sweep's group's constants)."""
        c = self.consts
        m = self._init_motion(rng, self.cfg.scenario == "dynamic" if dynamic is None else bool(dynamic))
        q = np.asarray(c.q_rest, np.float64)
        self._load(q, np.zeros_like(q), q, m.obstacle_pos, m.target_pos)
        mujoco.mj_kinematics(self.model, self.data)
        ee, _, cx, cm = self._frames()
        t, obs, info = self._initial(m, c.q_rest, ee, cx, cm, reward_values, rng if self.cfg.perturbed else None)
        zero = jnp.zeros(())
        return State(CpuPandaState(q.copy(), np.zeros_like(q), q.copy(), t), obs, zero, zero, task.zero_metrics(), info)

    def step(self, state: State, action) -> State:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.action_size,):
            raise ValueError(f"action must have shape ({self.action_size},), got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action}")
        batch = jax.tree.map(lambda x: np.asarray(x)[None], state)
        return jax.tree.map(lambda x: x[0], self.step_many(batch, action[None]))

    def step_many(self, states: State, actions) -> State:
        """:meth:`step` for states stacked on a leading axis (``stack_states``), actions (n, 3):
        MuJoCo C steps each state in turn, each jitted part runs once for all. Leaves come back
        as numpy arrays."""
        actions = np.asarray(actions, dtype=np.float64)
        ps = states.pipeline_state
        n = ps.qpos.shape[0]
        if actions.shape != (n, self.action_size):
            raise ValueError(f"actions must have shape ({n}, {self.action_size}), got {actions.shape}")
        t, target, m_new, target_pos, invalid = self._prepare(ps.task, actions)
        q = np.array(ps.qpos, np.float64)
        for _ in range(self.cfg.ik_iterations):
            kin = [np.stack(x) for x in zip(*(self._joint_frames(q_i) for q_i in q))]
            q = np.asarray(self._dls(q, *kin, target), np.float64)
        obstacle_pos, target_pos = np.asarray(m_new.obstacle_pos), np.asarray(target_pos)
        joints, frames = [], []
        for i in range(n):
            self._load(ps.qpos[i], ps.qvel[i], ps.ctrl[i], obstacle_pos[i], target_pos[i])
            self._move(q[i])
            frames.append(self._frames())
            joints.append((self.data.qpos.copy(), self.data.qvel.copy(), self.data.ctrl.copy()))
        ee, _, cx, cm = (np.stack(x) for x in zip(*frames))
        out = self._finish(t, m_new, q, ee, cx, cm, invalid)  # t: the perturbation's queue and key advanced
        t, obs, reward, done, metrics, info = jax.tree.map(np.asarray, out)
        new = CpuPandaState(*(np.stack(x) for x in zip(*joints)), t)
        return states.replace(
            pipeline_state=new,
            obs=obs,
            reward=reward,
            done=done,
            metrics={**states.metrics, **metrics},
            info={**states.info, **info},
        )

    def kinematics(self, q):
        """End-effector position, orientation and Jacobians at joints ``q`` (MuJoCo C)."""
        ee, rot, xaxis, xanchor = self._joint_frames(q)
        return ee, rot, *ik.hinge_jacobian(xaxis, xanchor, ee)

    def _joint_frames(self, q):
        """End-effector position and orientation, the joints' world axes and anchors at ``q`` (MuJoCo C)."""
        d = self.data
        d.qpos[:] = q
        mujoco.mj_kinematics(self.model, d)
        s = self.scene.ee_site
        return d.site_xpos[s].copy(), d.site_xmat[s].reshape(3, 3).copy(), np.array(d.xaxis), np.array(d.xanchor)

    def _frames(self):
        d, s, caps = self.data, self.scene.ee_site, self.scene.capsule_geoms
        return (
            d.site_xpos[s].copy(),
            d.site_xmat[s].reshape(3, 3).copy(),
            d.geom_xpos[caps].copy(),
            d.geom_xmat[caps].reshape(-1, 3, 3).copy(),
        )

    def _move(self, q):
        """The loaded state's step to joint targets ``q``: the joints set to them in kinematic dynamics
        (the velocity their change over ``ctrl_dt``), ``n_substeps`` of ``mj_step`` towards them in
        physics; then ``mj_kinematics``, so that :meth:`_frames` reads the new pose."""
        d = self.data
        if self.cfg.dynamics == "kinematic":
            d.qvel[:] = (q - d.qpos) / self.cfg.ctrl_dt
            d.qpos[:] = q
            d.ctrl[:] = q
        else:
            d.ctrl[:] = q
            for _ in range(self.n_substeps):
                mujoco.mj_step(self.model, d)
        mujoco.mj_kinematics(self.model, d)

    def _load(self, qpos, qvel, ctrl, obstacle_pos, target_pos):
        d = self.data
        d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, ctrl
        d.qacc_warmstart[:] = 0.0
        d.time = 0.0
        d.mocap_pos[self.scene.obstacle_mocap] = np.asarray(obstacle_pos)
        d.mocap_pos[self.scene.target_mocap] = np.asarray(target_pos)


def stack_states(states) -> State:
    """Several states of this backend as one batch for :meth:`PandaCpuEnv.step_many` (numpy leaves)."""
    return jax.tree.map(lambda *x: np.stack([np.asarray(v) for v in x]), *states)
