"""The CPU backend: MuJoCo C physics and kinematics, the same task logic as MJX.

Functional like the MJX backend (``reset(key) -> State``, ``step(state, action) -> State``, no
hidden episode state): each step loads the state's joints into one scratch ``MjData``, so any
number of states can be stepped in any order. The IK arithmetic, motion, distances, rewards and
observations are the shared jitted functions of :mod:`netm_jax.envs.task`; only the Jacobians
and the physics come from MuJoCo C. Tests use this backend; it is also what the Gymnasium wrapper
drives.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State
from flax import struct

from netm_jax.envs import ik, motion, task
from netm_jax.envs.config import EnvConfig
from netm_jax.envs.mjx_env import substeps
from netm_jax.envs.scene import load_scene


@struct.dataclass
class CpuPandaState:
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    task: task.TaskState


class PandaCpuEnv:
    backend = "cpu"

    def __init__(self, cfg: EnvConfig):
        self.cfg = cfg
        self.scene = load_scene(cfg.scene_path, cfg.contacts)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.n_substeps = substeps(cfg, self.model.opt.timestep)
        self.consts = task.constants(self.scene)
        c = self.consts
        self._jacp = np.zeros((3, self.model.nv))
        self._jacr = np.zeros((3, self.model.nv))
        self._init_motion = jax.jit(lambda key, dynamic: motion.init_motion(key, cfg, c.shoulder, c.hand, dynamic))
        self._initial = jax.jit(functools.partial(task.initial_task, cfg, c))
        self._prepare = jax.jit(self._prepare_impl)
        self._dls = jax.jit(
            lambda q, ee, rot, jp, jr, target: ik.dls_update(q, ee, rot, jp, jr, target, c.rot_des, c.q_rest, c.q_low, c.q_high, cfg)
        )
        self._finish = jax.jit(functools.partial(task.finish_step, cfg, c))

    @property
    def observation_size(self) -> int:
        return self.cfg.observation_size

    @property
    def action_size(self) -> int:
        return self.cfg.action_size

    def _prepare_impl(self, t: task.TaskState, action):
        action, invalid = task.clean_action(self.cfg, action)
        return task.ik_target(self.cfg, t.ee_pos, action), motion.advance(t.motion, self.cfg, self.cfg.ctrl_dt), invalid

    def reset(self, rng, dynamic=None, reward_values=None) -> State:
        """``dynamic``: None = the config's scenario; a bool chooses this episode's.
        ``reward_values``: as the MJX backend's (a reward sweep's group's constants)."""
        c = self.consts
        m = self._init_motion(rng, self.cfg.scenario == "dynamic" if dynamic is None else bool(dynamic))
        q = np.asarray(c.q_rest, np.float64)
        self._load(q, np.zeros_like(q), q, m)
        mujoco.mj_kinematics(self.model, self.data)
        ee, _, cx, cm = self._frames()
        t, obs, info = self._initial(m, c.q_rest, ee, cx, cm, reward_values)
        zero = jnp.zeros(())
        return State(CpuPandaState(q.copy(), np.zeros_like(q), q.copy(), t), obs, zero, zero, task.zero_metrics(), info)

    def step(self, state: State, action) -> State:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.action_size,):
            raise ValueError(f"action must have shape ({self.action_size},), got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action}")
        ps = state.pipeline_state
        target, m_new, invalid = self._prepare(ps.task, action)
        q = ps.qpos.copy()
        for _ in range(self.cfg.ik_iterations):
            q = np.asarray(self._dls(q, *self.kinematics(q), target), np.float64)
        self._load(ps.qpos, ps.qvel, ps.ctrl, m_new)
        if self.cfg.dynamics == "kinematic":
            self.data.qvel[:] = (q - ps.qpos) / self.cfg.ctrl_dt
            self.data.qpos[:] = q
            self.data.ctrl[:] = q
        else:
            self.data.ctrl[:] = q
            for _ in range(self.n_substeps):
                mujoco.mj_step(self.model, self.data)
        mujoco.mj_kinematics(self.model, self.data)
        ee, _, cx, cm = self._frames()
        t, obs, reward, done, metrics, info = self._finish(ps.task, m_new, q, ee, cx, cm, invalid)
        d = self.data
        new = CpuPandaState(d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), t)
        return state.replace(pipeline_state=new, obs=obs, reward=reward, done=done, metrics={**state.metrics, **metrics}, info={**state.info, **info})

    def kinematics(self, q):
        """End-effector position, orientation and Jacobians at joints ``q`` (MuJoCo C)."""
        d = self.data
        d.qpos[:] = q
        mujoco.mj_kinematics(self.model, d)
        s = self.scene.ee_site
        return d.site_xpos[s].copy(), d.site_xmat[s].reshape(3, 3).copy(), *ik.hinge_jacobian(np.array(d.xaxis), np.array(d.xanchor), d.site_xpos[s].copy())

    def _frames(self):
        d, s, caps = self.data, self.scene.ee_site, self.scene.capsule_geoms
        return d.site_xpos[s].copy(), d.site_xmat[s].reshape(3, 3).copy(), d.geom_xpos[caps].copy(), d.geom_xmat[caps].reshape(-1, 3, 3).copy()

    def _load(self, qpos, qvel, ctrl, m: motion.Motion):
        d = self.data
        d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, ctrl
        d.qacc_warmstart[:] = 0.0
        d.time = 0.0
        d.mocap_pos[self.scene.obstacle_mocap] = np.asarray(m.obstacle_pos)
        d.mocap_pos[self.scene.target_mocap] = np.asarray(m.target_pos)
