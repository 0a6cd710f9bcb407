"""The CPU backend as a jittable environment: MuJoCo C's physics reached through a host callback.

:class:`~netm_jax.envs.cpu_env.PandaCpuEnv` steps on the host: a step is six jitted calls (the
action and motion, one call per IK iteration, the task's scoring) around MuJoCo C, and the CPU
training loop around it makes two more a step (act, learn). Here the step is one pure JAX function,
so ``jit``, ``vmap`` and ``lax.scan`` work and the CPU backend trains through the MJX backend's loop
(``TrainConfig.cpu_loop="jit"``: one call per chunk of episodes, ``train.make_chunk``).

What comes from where:
- the physics (``n_substeps`` of ``mj_step``, or the joints set in kinematic dynamics) and the frames
  after it: MuJoCo C, one callback a step on a scratch ``MjData`` loaded from the state
  (``qacc_warmstart`` zeroed, so that a step depends on its state alone), as ``PandaCpuEnv`` does.
  The callback is :func:`~netm_jax.envs.host_call.host_call`, not ``jax.pure_callback``: that one
  puts each of the six arrays on the device as a ``jax.Array`` on the way in, and a step's callback
  cost 0.64 ms there against 0.28 ms (the whole env step at one state, 2-core CPU,
  docs/performance.md);
- the IK's kinematics: ``chain_fk`` in JAX (tested against ``mj_kinematics``), not MuJoCo C: the IK
  would need four callbacks a step;
- the rest (action, motion, distances, rewards, observation): the same ``task`` functions as both
  other backends.
The joints are carried in float32 between steps (MJX's precision) where ``PandaCpuEnv`` keeps
MuJoCo's float64; a rollout of the same actions agrees with ``PandaCpuEnv``'s to about 1e-5
(tests/test_callback_env.py).

The callback gets a batch (``broadcast_all``, as ``pure_callback``'s ``vmap_method``, flattened over
any number of leading axes: seeds, environments) and loops over it in Python with ``PandaCpuEnv``'s
own calls on its scratch ``MjData``, under a lock: several CPU devices may run their shards'
callbacks at once. (An ``MjData`` a thread, in a ``threading.local``, crashed the process: XLA's threads get a Python
thread state only for the callback, and the local's ``MjData`` went with it.)
"""

from __future__ import annotations

import netm_jax.envs.quiet_mjx  # noqa: F401, I001 (before brax and mujoco.mjx)

import threading

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State

from netm_jax.envs import chain_fk, ik, loops, motion, task
from netm_jax.envs.config import EnvConfig, SizesFromConfig
from netm_jax.envs.cpu_env import CpuPandaState, PandaCpuEnv
from netm_jax.envs.host_call import host_call
from netm_jax.validation import ConfigError


class PandaCallbackEnv(SizesFromConfig):
    backend = "cpu"

    def __init__(self, cfg: EnvConfig):
        self.cfg = cfg
        # The host-stepped backend's scene, constants and MuJoCo C calls (its MjData the callback's scratch).
        self.host = PandaCpuEnv(cfg)
        self.scene, self.model, self.consts = self.host.scene, self.host.model, self.host.consts
        self._lock = threading.Lock()
        self._nq, self._ncap = self.model.nq, len(self.scene.capsule_geoms)
        try:
            self._chain = chain_fk.chain(self.model, self.scene.ee_site, self.scene.capsule_geoms)
        except ConfigError as e:  # its advice (fk='mjx') is the MJX backend's; here the way out is the host loop
            raise ConfigError(
                f"{str(e).split(';')[0]}; the cpu backend's jitted loop takes the IK's kinematics from the hinge "
                "chain: "
                "set cpu_loop='host'"
            ) from None
        # Every episode starts at the rest pose, so its frames are computed once (as the MJX backend does).
        self.host.data.qpos[:] = np.asarray(self.consts.q_rest, np.float64)
        mujoco.mj_kinematics(self.model, self.host.data)
        self._rest_frames = tuple(jnp.asarray(x, jnp.float32) for x in self.host._frames())

    # -- the env ------------------------------------------------------------------------------
    def reset(self, rng, dynamic=None, reward_values=None) -> State:
        """As :meth:`PandaCpuEnv.reset <netm_jax.envs.cpu_env.PandaCpuEnv.reset>`, traceable:
        ``dynamic`` None, a bool or a traced bool; ``reward_values`` None or a dict of scalars."""
        c = self.consts
        m = motion.init_motion(rng, self.cfg, c.shoulder, c.hand, dynamic)
        ee, _, cx, cm = self._rest_frames
        t, obs, info = task.initial_task(self.cfg, c, m, c.q_rest, ee, cx, cm, reward_values, rng)
        q = jnp.asarray(c.q_rest, jnp.float32)
        zero = jnp.zeros(())
        return State(CpuPandaState(q, jnp.zeros_like(q), q, t), obs, zero, zero, task.zero_metrics(), info)

    def step(self, state: State, action) -> State:
        cfg, c = self.cfg, self.consts
        ps = state.pipeline_state
        t = ps.task
        t, action, invalid = task.begin_step(cfg, t, action)
        target = task.ik_target(cfg, t.ee_pos, action)
        m_new = motion.advance(t.motion, cfg, cfg.ctrl_dt)

        def iteration(q):
            return ik.dls_update(
                q, *chain_fk.kinematics(self._chain, q), target, c.rot_des, c.q_rest, c.q_low, c.q_high, cfg
            )

        q = loops.repeat(cfg.ik_iterations, iteration, jnp.asarray(ps.qpos, jnp.float32))
        qpos, qvel, ctrl, ee, cx, cm = self.physics(ps.qpos, ps.qvel, ps.ctrl, m_new.obstacle_pos, m_new.target_pos, q)
        t, obs, reward, done, metrics, info = task.finish_step(cfg, c, t, m_new, q, ee, cx, cm, invalid)
        new = CpuPandaState(qpos, qvel, ctrl, t)
        return state.replace(
            pipeline_state=new,
            obs=obs,
            reward=reward,
            done=done,
            metrics={**state.metrics, **metrics},
            info={**state.info, **info},
        )

    # -- MuJoCo C, through callbacks ------------------------------------------------------------
    def physics(self, qpos, qvel, ctrl, obstacle_pos, target_pos, q):
        """The step's motion from (qpos, qvel, ctrl) with the cubes and target at their new
        positions and the joints commanded to ``q``: ``n_substeps`` of ``mj_step`` in physics
        dynamics, the joints set to ``q`` in kinematic; then the frames. Returns (qpos, qvel,
        ctrl, end-effector position (3,), capsule positions (ncap, 3), capsule orientations
        (ncap, 3, 3))."""
        nq, ncap = self._nq, self._ncap
        shapes = (_f32(nq), _f32(nq), _f32(nq), _f32(3), _f32(ncap, 3), _f32(ncap, 3, 3))
        return host_call(self._physics_host, shapes, qpos, qvel, ctrl, obstacle_pos, target_pos, q)

    def _physics_host(self, qpos, qvel, ctrl, obstacle_pos, target_pos, q):
        nq, ncap = self._nq, self._ncap
        lead = np.shape(q)[:-1]
        qpos, qvel, ctrl, q = (np.asarray(x, np.float64).reshape(-1, nq) for x in (qpos, qvel, ctrl, q))
        n = len(q)
        obstacle_pos, target_pos = np.asarray(obstacle_pos).reshape(n, -1, 3), np.asarray(target_pos).reshape(n, 3)
        out = (
            np.empty((n, nq), np.float32),
            np.empty((n, nq), np.float32),
            np.empty((n, nq), np.float32),
            np.empty((n, 3), np.float32),
            np.empty((n, ncap, 3), np.float32),
            np.empty((n, ncap, 3, 3), np.float32),
        )
        host, d = self.host, self.host.data
        with self._lock:
            for i in range(n):  # PandaCpuEnv.step_many's calls
                host._load(qpos[i], qvel[i], ctrl[i], obstacle_pos[i], target_pos[i])
                host._move(q[i])
                ee, _, cx, cm = host._frames()
                out[0][i], out[1][i], out[2][i] = d.qpos, d.qvel, d.ctrl
                out[3][i], out[4][i], out[5][i] = ee, cx, cm
        return tuple(x.reshape(lead + x.shape[1:]) for x in out)


def _f32(*shape):
    return jax.ShapeDtypeStruct(shape, jnp.float32)
