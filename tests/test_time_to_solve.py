"""benchmarks/time_to_solve.py's command line: settings and reward constants checked before anything compiles."""

import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))

import time_to_solve  # noqa: E402


def test_settings_and_reward_constants_parse():
    assert time_to_solve.parse_setting("256x4") == (256, 4)
    assert time_to_solve.parse_reward_set("c2_local=15") == ("c2_local", 15.0)
    for bad in ("256", "0x1", "ax2"):
        with pytest.raises(Exception, match="is not ENVSxUPDATES"):
            time_to_solve.parse_setting(bad)
    with pytest.raises(Exception, match="--reward-set: 'c2' is not KEY=NUMBER"):
        time_to_solve.parse_reward_set("c2")


def test_the_env_config_carries_the_constants_and_bad_ones_stop_with_the_field(tmp_path):
    args = time_to_solve.argparse.Namespace(reward="gsr", reward_set=[("c2", 0.0), ("c2_local", 15.0), ("delta", 8.0)], dynamics="kinematic")
    cfg = time_to_solve.env_config(args)
    assert (cfg.scenario, cfg.reward.name, cfg.reward.c2, cfg.reward.c2_local, cfg.reward.delta) == ("dynamic", "gsr", 0.0, 15.0, 8.0)
    assert time_to_solve.reward_label(args) == "GSR, c2 = 0, c2_local = 15, delta = 8"
    out = tmp_path / "never.json"
    for flags, message in ((["--reward-set", "phii=1"], "unknown reward constant"), (["--reward", "osr", "--reward-set", "c2_local=1"], "reward.c2_local")):
        with pytest.raises(SystemExit, match=message):
            time_to_solve.main([*flags, "--out", str(out)])
    assert not out.exists()  # stopped before any setting ran


def test_set_reaches_the_config_and_a_bad_field_stops_before_compiling(tmp_path):
    args = time_to_solve.argparse.Namespace(
        reward="osr", reward_set=[], dynamics="kinematic", target_entropy=None, no_backup_entropy=True, capacity=2000,
        seeds=1, seed=0, episodes=4, warmup_steps=10, chunk=2, set=["agent.critic_lr=3e-4", "batch_size=32"],
    )  # fmt: skip
    cfg = time_to_solve.train_config(4, 1, args)
    assert (cfg.agent.critic_lr, cfg.batch_size, cfg.agent.backup_entropy, cfg.num_envs) == (3e-4, 32, False, 4)
    out = tmp_path / "never.json"
    for flags, message in (
        (["--set", "agent.critic_lrr=1"], "unknown config key 'agent.critic_lrr'"),
        (["--set", "agent.critic_lr=-1"], r"agent.critic_lr=-1 is out of range: allowed in \(0.0, inf\]"),
        (["--target-entropy", "3"], "agent.target_entropy=3.0 is out of range: allowed at most"),
        (["--set", "agent.target_entropy=3"], "agent.target_entropy=3 is out of range: allowed at most"),
    ):
        with pytest.raises(SystemExit, match=message):
            time_to_solve.main([*flags, "--out", str(out)])
    assert not out.exists()
