"""experiments/grid.py: a run that raises is recorded and the grid goes on; the next call tries it again."""

import json
import pathlib

import pytest

from experiments import grid
from netm_jax import runner


def _fake_train(fail: set, calls: list):
    def train(cfg, run_dir, **kw):
        calls.append(run_dir)
        if any(run_dir.endswith(n) for n in fail):
            raise runner.PrefillError("GAIL pre-fill: M_e holds [0] of 16 transitions")
        pathlib.Path(run_dir).mkdir(parents=True, exist_ok=True)
        (pathlib.Path(run_dir) / "summary.json").write_text("{}")
        return {"final_100": {}}

    return train


def test_a_failing_run_is_recorded_and_the_next_runs_then_retried(tmp_path, monkeypatch, capsys):
    cfg = grid.PRESETS["smoke"].config()
    named = [("a", ["a"], cfg), ("b", ["b"], cfg)]
    calls = []
    monkeypatch.setattr(runner, "train", _fake_train({"a"}, calls))
    results = grid.run_all(named, tmp_path, "r.json", progress=False)
    assert [c.rsplit("/", 1)[-1] for c in calls] == ["a", "b"]  # b still got its turn
    assert sorted(results["runs"]) == ["b"] and list(grid.failures(results)) == ["a"]
    assert "PrefillError: GAIL pre-fill" in grid.failures(results)["a"]["error"]
    assert json.loads((tmp_path / "r.json").read_text())["failed"]["a"]["error"].startswith("PrefillError")
    assert grid.failure_lines(results) == [f"- `a` failed on {grid.card()}: PrefillError: GAIL pre-fill: M_e holds [0] of 16 transitions"]
    assert "a: failed (PrefillError" in capsys.readouterr().err
    calls.clear()
    monkeypatch.setattr(runner, "train", _fake_train(set(), calls))
    results = grid.run_all(named, tmp_path, "r.json", progress=False)  # b is complete: only a again
    assert [c.rsplit("/", 1)[-1] for c in calls] == ["a"]
    assert sorted(results["runs"]) == ["a", "b"] and grid.failures(results) == {}


def test_table2_names_a_failed_run_and_exits_non_zero(tmp_path, monkeypatch):
    from experiments import table2

    monkeypatch.setattr(runner, "train", _fake_train({"sac-netm-osr-both"}, []))
    with pytest.raises(SystemExit, match="sac-netm-osr-both"):
        table2.main(["--preset", "smoke", "--out", str(tmp_path), "--only", "sac-netm-osr-both", "--quiet"])
    md = (tmp_path / "table2.md").read_text()
    assert "- `sac-netm-osr-both` failed on" in md and "| NETM-SAC | not run" in md


def test_runs_of_another_process_sharing_the_folder_are_kept(tmp_path, monkeypatch):
    """Two processes run disjoint names into one folder (gpu_session's TABLE2_SPLIT): an entry the
    other one records while this one trains must survive this one's write, and be returned."""
    cfg = grid.PRESETS["smoke"].config()
    inner = _fake_train(set(), [])

    def train(cfg, run_dir, **kw):  # the other process finishes "other" while "mine" trains
        with grid._locked_results(tmp_path / "r.json") as results:
            results["runs"]["other"] = {"key": ["other"], "summary": {}, "wall_s": 1.0, "card": "x", "config": {}}
        return inner(cfg, run_dir, **kw)

    monkeypatch.setattr(runner, "train", train)
    results = grid.run_all([("mine", ["mine"], cfg)], tmp_path, "r.json", progress=False)
    assert sorted(results["runs"]) == ["mine", "other"]
    assert sorted(json.loads((tmp_path / "r.json").read_text())["runs"]) == ["mine", "other"]
    assert not list(tmp_path.glob(".r.json.tmp"))
