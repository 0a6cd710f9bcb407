"""Bad input gets a clear error naming the field and what is allowed."""

import pathlib

import pytest

from netm_jax import envs
from netm_jax.envs.scene import load_scene
from netm_jax.validation import ConfigError


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"scenario": "dynamc"}, "scenario='dynamc' is not one of 'static', 'dynamic'; did you mean 'dynamic'"),
        ({"reward": "gs"}, "reward='gs' is not one of"),
        ({"backend": "gpu"}, "backend='gpu' is not one of 'mjx', 'cpu'"),
        ({"dynamics": "kin"}, "dynamics='kin'"),
        ({"obstacle_obs": "first"}, "obstacle_obs='first'"),
        ({"fk": "fast"}, "fk='fast'"),
        ({"eps": -0.05}, r"reward.eps=-0.05 is out of range: allowed in \(0.0, inf\]"),
        ({"episode_length": 0}, "episode_length=0 is out of range"),
        ({"episode_length": 2.5}, "episode_length=2.5 must be an integer"),
        ({"action_low": (0.1, -0.1, -0.1)}, "action_low/action_high is not a box: axis 0"),
        ({"action_low": (-0.1, -0.1)}, "action_low/action_high must be two sequences of 3 numbers"),
        ({"obstacle_speed": (0.2, 0.1)}, r"obstacle_speed\[1\]=0.1 is out of range"),
        ({"target_high": (0.9, 0.3, 0.55)}, "target_low/target_high must lie inside workspace"),
        ({"ik_iterations": 0}, "ik_iterations=0"),
        ({"ctrl_dt": 0.0}, "ctrl_dt=0.0"),
        ({"epsilon": 0.1}, "unknown environment option 'epsilon'"),
        ({"ik_itrations": 3}, "did you mean 'ik_iterations'"),
    ],
)
def test_bad_config(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        envs.make_config(**kwargs)


def test_ctrl_dt_must_be_a_multiple_of_the_timestep():
    with pytest.raises(ConfigError, match="whole multiple of the scene timestep"):
        envs.make(backend="cpu", ctrl_dt=0.0123)


def test_missing_scene_file(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        envs.make(backend="cpu", scene_path=str(tmp_path / "nope.xml"))


def test_malformed_scene_file(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(ConfigError, match="is not a valid MJCF file"):
        load_scene(str(bad))


def test_scene_without_the_task_bodies(tmp_path):
    other = tmp_path / "other.xml"
    other.write_text(
        pathlib.Path(load_scene.__globals__["DEFAULT_SCENE"]).read_text().replace('name="obstacle2"', 'name="cube2"')
    )
    with pytest.raises(ConfigError, match="no geom named 'obstacle2'"):
        load_scene(str(other))
