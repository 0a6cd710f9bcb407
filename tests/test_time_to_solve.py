"""benchmarks/time_to_solve.py: settings, rewards and config fields checked before anything compiles."""

import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))

import time_to_solve


def test_settings_parse():
    assert time_to_solve.parse_setting("256x4") == (256, 4)
    for bad in ("256", "0x1", "ax2"):
        with pytest.raises(Exception, match="is not ENVSxUPDATES"):
            time_to_solve.parse_setting(bad)


def test_the_rewards_are_osr_and_osr_with_the_arrival_bonus():
    assert time_to_solve.env_config("osr").reward.name == "osr"
    cfg = time_to_solve.env_config("osr+r2")
    assert (
        cfg.scenario,
        cfg.reward.name,
        cfg.reward.c2,
        cfg.reward.c3,
        cfg.reward.tau,
        cfg.reward.c2_local,
        cfg.reward.delta,
    ) == ("dynamic", "gsr", 0.0, 0.0, 0.0, 15.0, 8.0)


def test_set_reaches_the_config_and_a_bad_field_stops_before_compiling(tmp_path):
    args = time_to_solve.argparse.Namespace(
        dynamics="kinematic",
        capacity=2000,
        seeds=1,
        seed=0,
        episodes=4,
        warmup_steps=10,
        chunk=2,
        set=["agent.critic_lr=3e-4", "batch_size=32"],
    )
    cfg = time_to_solve.train_config("osr", 4, 1, args)
    assert (cfg.agent.critic_lr, cfg.batch_size, cfg.num_envs) == (3e-4, 32, 4)
    for flags, message in (
        (["--set", "agent.critic_lrr=1"], "unknown config key 'agent.critic_lrr'"),
        (["--set", "agent.critic_lr=-1"], r"agent.critic_lr=-1 is out of range: allowed in \(0.0, inf\]"),
        (["--set", "agent.target_entropy=3"], "agent.target_entropy=3 is out of range: allowed at most"),
    ):
        with pytest.raises(SystemExit, match=message):
            time_to_solve.main([*flags, "--results", str(tmp_path)])
    assert not any(tmp_path.iterdir())  # stopped before any run, nothing written
