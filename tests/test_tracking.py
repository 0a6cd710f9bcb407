"""Experiment trackers beside the run folder: Weights & Biases through a stand-in module (it is not installed
here), and its one-line refusal where it is missing."""

import pytest
from test_cli import SMALL, _exit_code

from netm_jax.cli import main


def test_wandb_gets_every_row_and_the_config_and_is_refused_in_one_line_when_missing(tmp_path, monkeypatch, capsys):
    import importlib.machinery
    import sys
    import types

    calls = {"log": [], "init": None, "finished": False}

    class FakeRun:
        def log(self, row, step):
            calls["log"].append((step, row))

        def finish(self):
            calls["finished"] = True

    fake = types.ModuleType("wandb")
    fake.__spec__ = importlib.machinery.ModuleSpec("wandb", None)
    fake.util = types.SimpleNamespace(generate_id=lambda: "abc123")
    fake.init = lambda **kw: calls.update(init=kw) or FakeRun()
    monkeypatch.setitem(sys.modules, "wandb", fake)
    out = tmp_path / "run"
    assert main(["train", "--out", str(out), *SMALL, "--wandb", "offline"]) == 0
    init = calls["init"]
    assert init["mode"] == "offline" and init["id"] == "abc123" and init["dir"] == str(out)
    assert init["config"]["agent"]["hidden"] == [16] and (out / "wandb_id.txt").read_text() == "abc123"
    assert [step for step, _ in calls["log"]] == [1, 2] and calls["finished"]
    row = calls["log"][0][1]
    assert {"mean/accuracy", "seed0/accuracy", "seed1/accuracy"} <= set(row)
    assert row["mean/accuracy"] == (row["seed0/accuracy"] + row["seed1/accuracy"]) / 2

    # A tracker that fails to start (no network, no login) leaves the folder as a refusal does: no run in it.
    def refuse(**kw):
        raise RuntimeError("no network")

    fake.init = refuse
    with pytest.raises(RuntimeError, match="no network"):
        main(["train", "--out", str(tmp_path / "offline"), *SMALL, "--wandb"])
    assert not (tmp_path / "offline" / "config.json").exists()
    assert main(["train", "--out", str(tmp_path / "offline"), *SMALL]) == 0  # no --overwrite needed, lock released

    monkeypatch.delitem(sys.modules, "wandb")
    find = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "wandb" else find(name, *a))
    capsys.readouterr()
    assert _exit_code(["train", "--out", str(tmp_path / "other"), *SMALL, "--wandb"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--wandb needs Weights & Biases: pip install wandb" in err and err.count("\n") == 0
    assert not (tmp_path / "other").exists()
