"""NETM's demonstrations: the held-out split, the .npz file and its refusals, the command, the memo."""

import json

import numpy as np
import pytest

from netm_jax import envs
from netm_jax.gail import demos
from netm_jax.gail.demos import split_demos
from netm_jax.validation import ConfigError

from test_gail import _fake_demos


def test_demo_split_holds_out_at_least_one_episode():
    assert split_demos(_fake_demos(1), 0.2) == (1, 0)
    assert split_demos(_fake_demos(2), 0.2) == (1, 1)
    assert split_demos(_fake_demos(10), 0.2) == (8, 2)
    assert split_demos(_fake_demos(10), 0.0) == (10, 0)


# -- the demos file --------------------------------------------------------------------------


def _env_cfg(**kw):
    return envs.make_config("dynamic", "osr", "mjx", **kw)


def test_demos_round_trip_and_validation(tmp_path):
    cfg = _env_cfg()
    d = _fake_demos(3)
    d = demos.Demos(d.obs, d.action, d.reward, d.next_obs, json.loads(json.dumps(demos._env_dict(cfg))), 5, 0)
    path = demos.save(str(tmp_path / "d" / "dynamic.npz"), d)
    back = demos.load(str(path), cfg)
    assert back.episodes == 3 and back.episodes_tried == 5 and np.array_equal(back.action, d.action)
    with pytest.raises(ConfigError, match=r"made with scenario='dynamic', this run has scenario='static'"):
        demos.load(str(path), envs.make_config("static", "osr", "mjx"))
    with pytest.raises(ConfigError, match="no such file"):
        demos.load(str(tmp_path / "missing.npz"), cfg)
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(ConfigError, match="is not an .npz archive"):
        demos.load(str(tmp_path / "junk.npz"), cfg)
    np.save(tmp_path / "one.npy", d.obs)  # np.load would give an array, not an archive
    with pytest.raises(ConfigError, match="is not an .npz archive"):
        demos.load(str(tmp_path / "one.npy"), cfg)
    np.savez(tmp_path / "partial.npz", obs=d.obs)
    with pytest.raises(ConfigError, match="missing action, reward, next_obs, env_config"):
        demos.load(str(tmp_path / "partial.npz"), cfg)
    short = demos.Demos(d.obs[:, :50], d.action[:, :50], d.reward[:, :50], d.next_obs[:, :50], d.env_config, 5, 0)
    demos.save(str(tmp_path / "short.npz"), short)
    with pytest.raises(ConfigError, match=r"obs has shape \(3, 50, 30\), this run needs \(3, 100, 30\)"):
        demos.load(str(tmp_path / "short.npz"), cfg)
    empty = demos.Demos(d.obs[:0], d.action[:0], d.reward[:0], d.next_obs[:0], d.env_config, 5, 0)
    demos.save(str(tmp_path / "empty.npz"), empty)
    with pytest.raises(ConfigError, match="zero successful demonstrations"):
        demos.load(str(tmp_path / "empty.npz"), cfg)


def test_demos_command_keeps_what_is_there(tmp_path, capsys, monkeypatch):
    """`netm-jax demos` refuses an existing file (before its rollout) unless --overwrite, and writes
    nothing when no episode succeeded."""
    from netm_jax import cli

    (tmp_path / "d.npz").write_bytes(b"kept")
    argv = ["demos", "--episodes", "2", "--out"]
    calls = []
    monkeypatch.setattr(demos, "generate", lambda cfg, n, seed: calls.append(n) or _fake_demos(0))
    assert cli.main([*argv, str(tmp_path / "d.npz")]) == 2
    assert "exists; pass --overwrite to replace it" in capsys.readouterr().err and calls == []
    assert cli.main([*argv, str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err and calls == []
    assert cli.main([*argv, str(tmp_path / "d.npz"), "--overwrite"]) == 1  # rolled, none succeeded
    assert "nothing written" in capsys.readouterr().err and calls == [2]
    assert (tmp_path / "d.npz").read_bytes() == b"kept"


def test_generated_demos_are_memoised_per_config_episodes_and_seed(monkeypatch):
    rolls = []

    def roll(env_cfg, scenarios, episodes, seed, env=None):
        rolls.append((tuple(scenarios) if len(scenarios) > 1 else scenarios[0], episodes, seed))
        d = _fake_demos(2)
        return {
            sc: demos.Demos(d.obs.copy(), d.action.copy(), d.reward.copy(), d.next_obs.copy(), {}, episodes, seed)
            for sc in scenarios
        }

    monkeypatch.setattr(demos, "_roll", roll)
    monkeypatch.setattr(demos, "_MEMO", {})
    static, dynamic = envs.make_config("static", "osr", "mjx"), envs.make_config("dynamic", "osr", "mjx")
    a = demos.generate(static, 20, 0)
    assert demos.generate(static.replace(backend="cpu"), 20, 0) is a  # the same rollout whatever the learner's backend
    demos.generate(static, 20, 1)
    demos.generate(dynamic, 20, 0)
    demos.generate(static, 21, 0)
    assert rolls == [("static", 20, 0), ("static", 20, 1), ("dynamic", 20, 0), ("static", 21, 0)]
    with pytest.raises(ValueError, match="read-only"):
        a.obs[0, 0, 0] = 1.0
    for seed in range(2, 12):  # at most _MEMO_SIZE kept, oldest out first
        demos.generate(static, 20, seed)
    assert len(demos._MEMO) == demos._MEMO_SIZE and demos.generate(static, 20, 11) is demos._MEMO[(static, 20, 11)]
    # Several scenarios: only those not memoised are rolled, together; each is then memoised alone.
    rolls.clear()
    both = demos.generate_scenarios(static, ["static", "dynamic"], 20, 11)
    assert rolls == [("dynamic", 20, 11)] and both["static"] is demos._MEMO[(static, 20, 11)]
    rolls.clear()
    demos.generate_scenarios(dynamic, ["dynamic", "static"], 20, 12)
    assert (
        rolls == [(("dynamic", "static"), 20, 12)] and demos.generate(static, 20, 12) is demos._MEMO[(static, 20, 12)]
    )


# -- end to end: demos file from the CLI, then NETM training with pre-fill and GAIL rounds -------
