"""``netm-jax render``: greedy episodes of a run's (or a policy file's) actor as a video.

The episodes roll on the CPU backend (MuJoCo C), whatever the run trained on, and each step is drawn
headless with ``mujoco.Renderer``: the arm, the cubes, the target, the end-effector's trail, and a
caption with the episode's accuracy and collisions so far. MP4 needs ``imageio`` with its ffmpeg
plugin (``pip install 'netm-jax[video]'``); without them, and for a ``.gif`` name, Pillow writes a GIF.

OpenGL comes from ``MUJOCO_GL`` (netm_jax/gl_backend.py picks it where it is unset), which must be
set before MuJoCo is imported: the ``netm-jax render`` command imports it first.
"""

from __future__ import annotations

import pathlib
from typing import Sequence

import numpy as np

TRAIL = np.array([1.0, 0.55, 0.0, 1.0])  # the end-effector's trail, orange


class Painter:
    """Draws a CPU env's states: the arm at its joints, the cubes and the target where the task has them,
    optionally the end-effector's trail, from one fixed camera."""

    def __init__(self, env, width: int = 480, height: int = 360):
        import mujoco

        self.env, self.data = env, mujoco.MjData(env.model)
        self.renderer = mujoco.Renderer(env.model, height, width)
        self.camera = mujoco.MjvCamera()
        self.camera.lookat[:] = (0.45, 0.0, 0.3)
        self.camera.distance, self.camera.azimuth, self.camera.elevation = 1.9, 140.0, -22.0

    def draw(self, state, trail=()) -> np.ndarray:
        import mujoco

        d, t, scene = self.data, state.pipeline_state.task, self.env.scene
        d.qpos[:] = state.pipeline_state.qpos
        d.mocap_pos[scene.obstacle_mocap] = t.motion.obstacle_pos
        d.mocap_pos[scene.target_mocap] = t.motion.target_pos
        mujoco.mj_kinematics(self.env.model, d)
        self.renderer.update_scene(d, self.camera)
        v = self.renderer.scene
        eye = np.eye(3).reshape(-1)
        for p in list(trail)[-(v.maxgeom - v.ngeom) :]:  # the path so far, as small spheres
            mujoco.mjv_initGeom(v.geoms[v.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.007, 0, 0]), p, eye, TRAIL)
            v.ngeom += 1
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()


def _caption(frame: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    draw.rectangle((0, 0, img.width, 18), fill=(0, 0, 0))
    draw.text((6, 3), text, fill=(255, 255, 255))
    return np.asarray(img)


def frames(
    source: str,
    episodes: int = 1,
    seed: int = 12345,
    agent_seed: int = 0,
    sets: Sequence[str] = (),
    width: int = 480,
    height: int = 360,
):
    """RGB frames (steps, height, width, 3) of ``agent_seed``'s greedy episodes, one array an episode, and
    each episode's final metrics."""
    import jax

    from netm_jax import evaluate, trained
    from netm_jax.envs.cpu_env import PandaCpuEnv
    from netm_jax.train import reset_kwargs_of
    from netm_jax.validation import ConfigError

    p = trained.policy_of(source)
    if not 0 <= agent_seed < p.seeds:
        raise ConfigError(f"--agent-seed must be in [0, {p.seeds - 1}] ({source} holds {p.seeds} seeds)")
    config = evaluate.scene_config(trained.config_of(p), sets, backend="cpu")
    env, length = PandaCpuEnv(config.env), config.env.episode_length
    painter = Painter(env, width, height)
    trails, shots = [[] for _ in range(episodes)], [[] for _ in range(episodes)]

    def draw(e, st):
        t = st.pipeline_state.task
        trails[e].append(np.asarray(t.ee_pos, np.float64))
        step = int(t.step)
        text = (
            f"episode {e + 1}/{episodes}  step {step}/{length}  accuracy "
            f"{100 * int(t.within_steps) / step:.0f} %  collisions {int(t.collision_steps)}"
        )
        shots[e].append(_caption(painter.draw(st, trails[e]), text))

    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    try:
        final, _ = evaluate.cpu_rollout(
            env, lambda obs: p(obs, seed=agent_seed), keys, length, False, reset_kwargs_of(config)(agent_seed), draw
        )
    finally:
        painter.close()
    out = [np.stack(s) for s in shots]
    finals = [{k: float(final[k][e]) for k in ("accuracy", "safe_rate", "success")} for e in range(episodes)]
    return out, finals


def write_video(episodes: Sequence[np.ndarray], out: str, fps: int = 20) -> pathlib.Path:
    """The episodes one after the other as ``out`` (.mp4 through imageio's ffmpeg, else .gif); the path
    written, which is the .gif beside ``out`` where no video encoder is installed."""
    path = pathlib.Path(out)
    if not path.suffix:
        path = path.with_name(path.name + ".mp4")
    clip = np.concatenate(list(episodes))
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() != ".gif":
        try:
            import warnings

            import imageio.v2 as imageio

            with warnings.catch_warnings():  # ffmpeg runs as a child: a fork that execs at once, not JAX in a fork
                warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
                imageio.mimwrite(path, clip, fps=fps, macro_block_size=8)
            return path
        except (ImportError, ValueError, RuntimeError):  # no imageio, or no ffmpeg plugin for it
            path = path.with_suffix(".gif")
    from PIL import Image

    images = [Image.fromarray(f) for f in clip]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0, optimize=True)
    return path


def render(source: str, out: str, episodes: int = 1, seed: int = 12345, agent_seed: int = 0, **kw) -> tuple:
    """(path written, each episode's final metrics)."""
    clips, finals = frames(source, episodes, seed, agent_seed, **kw)
    return write_video(clips, out), finals
