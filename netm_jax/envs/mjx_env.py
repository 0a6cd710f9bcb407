"""The MJX backend: the whole environment step is pure JAX (jit, vmap and scan all work).

Implements brax's ``Env`` interface, so brax's wrappers and trainers can drive it. The brax
``State.pipeline_state`` is a :class:`PandaState` holding both the ``mjx.Data`` and the task
state; brax's auto-reset wrapper therefore restores the whole environment, cubes and counters
included, not only the physics.
"""

from __future__ import annotations

import netm_jax.envs.quiet_mjx  # noqa: F401, I001 (before brax and mujoco.mjx)
import jax
import jax.numpy as jnp
import mujoco
from brax.envs.base import Env, State
from flax import struct
from mujoco import mjx

from netm_jax.envs import chain_fk, ik, ik_kernel, loops, motion, task
from netm_jax.envs.config import EnvConfig, SizesFromConfig
from netm_jax.envs.scene import load_scene


@struct.dataclass
class PandaState:
    """``data``: in ``physics`` dynamics the whole mjx.Data after the step's kinematics. In
    ``kinematic`` dynamics with ``fk="chain"`` or ``"kernel"`` only its qpos, qvel, ctrl and mocap_pos advance:
    the step's frames come from ``chain_fk`` (the task state holds what the task uses), and the
    derived fields (xpos, geom_xpos, ...) are those of the reset; call ``mjx.kinematics`` on it
    to get them at the current joints. After a reset the derived fields are the rest pose's with
    the cubes and the target at the model's own positions (their mocap_pos is the episode's).
    Otherwise the arm's frames in ``data`` are always those of its ``qpos``: the next step's IK
    starts from them (``PandaMjxEnv.current_kinematics``), so code that sets ``qpos`` must run
    ``mjx.kinematics`` too."""

    data: mjx.Data
    task: task.TaskState


class PandaMjxEnv(SizesFromConfig, Env):
    def __init__(self, cfg: EnvConfig):
        self.cfg = cfg
        self.scene = load_scene(cfg.scene_path, cfg.contacts, cfg.n_obstacles)
        self.n_substeps = substeps(cfg, self.scene.model.opt.timestep)
        self.consts = task.constants(self.scene)
        self.mx = mjx.put_model(self.scene.model)
        self._caps = jnp.asarray(self.scene.capsule_geoms)
        self._jnt_body = jnp.asarray(self.scene.model.jnt_bodyid)
        self._chain = (
            chain_fk.chain(self.scene.model, self.scene.ee_site, self.scene.capsule_geoms)
            if cfg.fk in ("chain", "kernel")
            else None
        )
        # fk="kernel": the IK's iterations (and in kinematic dynamics the step's frames) as one GPU kernel
        # (envs/ik_kernel.py).
        self._ik_kernel = None
        if cfg.fk == "kernel":
            c = self.consts
            self._ik_kernel = ik_kernel.build(
                ik_kernel.plan(
                    self._chain, cfg, c.q_rest, c.q_low, c.q_high, c.rot_des, final_frames=cfg.dynamics == "kinematic"
                )
            )
        # Whether a state's mjx.Data holds the frames at its own joints (PandaState): then the IK's
        # first iteration reads them instead of computing them again.
        self._frames_current = not (self._chain is not None and cfg.dynamics == "kinematic")
        # Every episode starts at the rest pose, so its kinematics is computed once here, by MuJoCo C
        # (within 3e-7 of mjx.kinematics): traced into each reset, make_data and the kinematics were
        # 5.9k of the reset's 8.6k operations, in every program that resets.
        rest = mujoco.MjData(self.scene.model)
        rest.qpos[:], rest.ctrl[:] = self.scene.ready_pose, self.scene.ready_pose
        mujoco.mj_kinematics(self.scene.model, rest)
        self._rest_data = mjx.put_data(self.scene.model, rest)
        self._rest_frames = self._frames(self._rest_data)

    # -- brax Env interface ------------------------------------------------------------------
    @property
    def backend(self) -> str:
        return "mjx"

    def reset(self, rng: jax.Array, dynamic=None, reward_values=None) -> State:
        """``dynamic``: None = the config's scenario; a bool (traced or not) chooses this episode's.
        ``reward_values``: None = the config's reward constants; a dict (rewards.SWEEPABLE keys,
        traced or not) sets this env's, carried in its state (a reward sweep's group)."""
        c = self.consts
        m = motion.init_motion(rng, self.cfg, c.shoulder, c.hand, dynamic)
        d = self._rest_data.replace(mocap_pos=self._mocap(self._rest_data, m))
        ee, _, cx, cm = self._rest_frames
        t, obs, info = task.initial_task(self.cfg, c, m, c.q_rest, ee, cx, cm, reward_values, rng)
        zero = jnp.zeros(())
        return State(PandaState(d, t), obs, zero, zero, task.zero_metrics(), info)

    def step(self, state: State, action: jax.Array) -> State:
        # ``info`` keeps keys other code put there (brax's wrappers keep their episode counters
        # and first states in it); ours are overwritten each step.
        cfg, c = self.cfg, self.consts
        d, t = state.pipeline_state.data, state.pipeline_state.task
        t, action, invalid = task.begin_step(cfg, t, action)
        target = task.ik_target(cfg, t.ee_pos, action)
        q = d.qpos
        # Named scopes label the compiled kernels by part (benchmarks/step_profile.py); they cost nothing.
        with jax.named_scope("ik"):
            if self._ik_kernel is not None:
                q, kernel_frames = self._ik_kernel(q, target)  # every iteration's kinematics inside (it is cheap there)
            else:

                def iteration(q, kinematics):
                    ee, rot, jacp, jacr = kinematics
                    return ik.dls_update(q, ee, rot, jacp, jacr, target, c.rot_des, c.q_rest, c.q_low, c.q_high, cfg)

                # The first iteration starts at d.qpos, where d's frames already are (the last step's
                # kinematics, or the reset's rest pose): one forward kinematics pass fewer a step.
                q = iteration(q, self.current_kinematics(d) if self._frames_current else self.kinematics(d, q))
                q = loops.repeat(
                    cfg.ik_iterations - 1, lambda q: iteration(q, self.kinematics(d, q)), q
                )  # unrolled on a GPU, a loop on a CPU (envs/loops.py)
        with jax.named_scope("motion"):
            m_new = motion.advance(t.motion, cfg, cfg.ctrl_dt)
            d = d.replace(mocap_pos=self._mocap(d, m_new))
        with jax.named_scope("physics"):
            if cfg.dynamics == "kinematic":
                d = d.replace(qpos=q, qvel=(q - d.qpos) / cfg.ctrl_dt, ctrl=q)
            else:
                d = d.replace(ctrl=q)
                d = jax.lax.fori_loop(0, self.n_substeps, lambda _, x: mjx.step(self.mx, x), d)
        with jax.named_scope("frames"):
            if self._chain is not None and cfg.dynamics == "kinematic":
                # The frames alone, not the whole mjx.Data (see PandaState); fk="kernel" computed them with the IK.
                f = kernel_frames if self._ik_kernel is not None else chain_fk.forward(self._chain, q)
                ee, cx, cm = f.site_pos, f.geom_pos, f.geom_mat
            else:
                d = mjx.kinematics(self.mx, d)
                ee, _, cx, cm = self._frames(d)
        with jax.named_scope("task"):
            t, obs, reward, done, metrics, info = task.finish_step(cfg, c, t, m_new, q, ee, cx, cm, invalid)
        return state.replace(
            pipeline_state=PandaState(d, t),
            obs=obs,
            reward=reward,
            done=done,
            metrics={**state.metrics, **metrics},
            info={**state.info, **info},
        )

    # -- backend pieces ----------------------------------------------------------------------
    def kinematics(self, d: mjx.Data, q):
        """End-effector position, orientation and (position, rotation) Jacobians at joints ``q``."""
        if self._chain is not None:
            return chain_fk.kinematics(self._chain, q)
        return self.current_kinematics(mjx.kinematics(self.mx, d.replace(qpos=q)))

    def current_kinematics(self, d: mjx.Data):
        """:meth:`kinematics` at ``d.qpos`` read from ``d``'s own frames, which every state this env
        makes holds at its joints (the step ends with ``mjx.kinematics``; a reset is the rest
        pose's) unless ``_frames_current`` is False (``fk="chain"`` in kinematic dynamics)."""
        s = self.scene.ee_site
        jacp, jacr = ik.hinge_jacobian(d.xaxis, d.xanchor, d.site_xpos[s])
        return d.site_xpos[s], d.site_xmat[s], jacp, jacr

    def _frames(self, d: mjx.Data):
        s = self.scene.ee_site
        return d.site_xpos[s], d.site_xmat[s], d.geom_xpos[self._caps], d.geom_xmat[self._caps]

    def _mocap(self, d: mjx.Data, m: motion.Motion):
        pos = d.mocap_pos.at[jnp.asarray(self.scene.obstacle_mocap)].set(m.obstacle_pos)
        return pos.at[self.scene.target_mocap].set(m.target_pos)


def substeps(cfg: EnvConfig, timestep: float) -> int:
    n = round(cfg.ctrl_dt / timestep)
    if n < 1 or abs(n * timestep - cfg.ctrl_dt) > 1e-9:
        from netm_jax.validation import ConfigError

        raise ConfigError(f"ctrl_dt={cfg.ctrl_dt} must be a whole multiple of the scene timestep {timestep}")
    return n
