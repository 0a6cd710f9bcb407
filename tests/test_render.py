"""Rendering: a few frames of greedy episodes drawn headless (OSMesa on a CPU), the arm and the cubes in them."""

import ctypes.util
import os

import numpy as np
import pytest


# CI installs Debian's libosmesa6 (.ci/run) and runs these; a machine without it and without another GL skips them.
pytestmark = pytest.mark.skipif(
    os.environ.get("MUJOCO_GL") not in ("osmesa", "egl")
    or ctypes.util.find_library("OSMesa" if os.environ.get("MUJOCO_GL") == "osmesa" else "EGL") is None,
    reason="headless rendering needs OSMesa (apt-get install libosmesa6) or EGL",
)


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory):
    from test_policy import fresh_policy

    _, _, p = fresh_policy("sac", 1, backend="cpu", dynamics="kinematic", episode_length=6, success_window=2)
    return p.save(tmp_path_factory.mktemp("policy") / "p.npz")


def _grey(frame):
    """Share of light, colourless pixels: the arm's capsules."""
    f = frame.astype(int)
    return float(((f.min(axis=-1) > 120) & (f.max(axis=-1) - f.min(axis=-1) < 30)).mean())


def _red(frame):
    """Share of pixels far redder than green or blue: the cubes, however lit."""
    r, g, b = np.moveaxis(frame.astype(int), -1, 0)
    return float(((r > 40) & (r > 2 * g) & (r > 2 * b)).mean())


def test_frames_show_the_arm_the_cubes_and_the_target(policy_file):
    from netm_jax import render

    clips, finals = render.frames(str(policy_file), episodes=1, width=160, height=120)
    assert len(clips) == 1 and clips[0].shape == (6, 120, 160, 3) and clips[0].dtype == np.uint8
    frame = clips[0][-1]
    assert frame.std() > 20  # not a blank or uniform image
    assert _grey(frame) > 0.02 and _red(frame) > 0.005, (_grey(frame), _red(frame))
    assert not np.array_equal(clips[0][0], clips[0][-1])  # the scene moves
    assert 0.0 <= finals[0]["accuracy"] <= 1.0


def test_a_video_file_is_written(policy_file, tmp_path, capsys):
    from netm_jax.cli import main

    assert main(["render", str(policy_file), "--out", str(tmp_path / "e.gif"), "--width", "96", "--height", "72"]) == 0
    assert (tmp_path / "e.gif").stat().st_size > 1000 and "wrote" in capsys.readouterr().out
    from PIL import Image

    with Image.open(tmp_path / "e.gif") as gif:
        assert gif.n_frames == 6 and gif.size == (96, 72)


def test_the_gymnasium_env_renders_rgb_arrays():
    import gymnasium

    import netm_jax.envs.gym  # noqa: F401

    env = gymnasium.make(
        "NetmPanda-static-v0", render_mode="rgb_array", dynamics="kinematic", episode_length=4, success_window=2
    )
    env.reset(seed=0)
    env.step(np.zeros(3, np.float32))
    frame = env.render()
    assert frame.shape == (360, 480, 3) and frame.std() > 20
    env.close()
    with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array'"):
        netm_jax.envs.gym.NetmPandaEnv(render_mode="human")
