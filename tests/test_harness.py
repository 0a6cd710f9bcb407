"""experiments/harness.py: a run that raises is recorded and the grid goes on; the next call tries it again."""

import json
import pathlib

import pytest

from experiments import harness, study_results
from netm_jax import host_loop, lockstep_grid, logger
from netm_jax.gail.rounds import PrefillError


def _fake_train(fail: set, calls: list):
    def train(cfg, run_dir, **kw):
        calls.append(run_dir)
        if any(run_dir.endswith(n) for n in fail):
            raise PrefillError("GAIL pre-fill: M_e holds [0] of 16 transitions")
        pathlib.Path(run_dir).mkdir(parents=True, exist_ok=True)
        (pathlib.Path(run_dir) / "summary.json").write_text("{}")
        return {"final_100": {}}

    return train


def test_a_failing_run_is_recorded_and_the_next_runs_then_retried(tmp_path, monkeypatch, capsys):
    cfg = harness.PRESETS["smoke"].config()
    named = [("a", ["a"], cfg), ("b", ["b"], cfg)]
    calls = []
    monkeypatch.setattr(host_loop, "train", _fake_train({"a"}, calls))
    results = harness.run_all(named, tmp_path, "r.json", progress=False)
    assert [c.rsplit("/", 1)[-1] for c in calls] == ["a", "b"]  # b still got its turn
    assert sorted(results["runs"]) == ["b"] and list(study_results.failures(results)) == ["a"]
    assert "PrefillError: GAIL pre-fill" in study_results.failures(results)["a"]["error"]
    assert json.loads((tmp_path / "r.json").read_text())["failed"]["a"]["error"].startswith("PrefillError")
    assert study_results.failure_lines(results) == [
        f"- `a` failed on {harness.card()}: PrefillError: GAIL pre-fill: M_e holds [0] of 16 transitions"
    ]
    assert "a: failed (PrefillError" in capsys.readouterr().err
    calls.clear()
    monkeypatch.setattr(host_loop, "train", _fake_train(set(), calls))
    results = harness.run_all(named, tmp_path, "r.json", progress=False)  # b is complete: only a again
    assert [c.rsplit("/", 1)[-1] for c in calls] == ["a"]
    assert sorted(results["runs"]) == ["a", "b"] and study_results.failures(results) == {}


def test_table2_names_a_failed_run_and_exits_non_zero(tmp_path, monkeypatch):
    from experiments import table2

    monkeypatch.setattr(host_loop, "train", _fake_train({"sac-netm-osr-both"}, []))
    with pytest.raises(SystemExit, match="sac-netm-osr-both"):
        table2.main(["--preset", "smoke", "--out", str(tmp_path), "--only", "sac-netm-osr-both", "--quiet"])
    md = (tmp_path / "table2.md").read_text()
    assert "- `sac-netm-osr-both` failed on" in md and "| NETM-SAC | not run" in md


def test_runs_of_another_process_sharing_the_folder_are_kept(tmp_path, monkeypatch):
    """Two processes run disjoint names into one folder (each with its own --only): an entry the
    other one records while this one trains must survive this one's write, and be returned."""
    cfg = harness.PRESETS["smoke"].config()
    inner = _fake_train(set(), [])

    def train(cfg, run_dir, **kw):  # the other process finishes "other" while "mine" trains
        with study_results.locked_results(tmp_path / "r.json") as results:
            results["runs"]["other"] = {"key": ["other"], "summary": {}, "wall_s": 1.0, "card": "x", "config": {}}
        return inner(cfg, run_dir, **kw)

    monkeypatch.setattr(host_loop, "train", train)
    results = harness.run_all([("mine", ["mine"], cfg)], tmp_path, "r.json", progress=False)
    assert sorted(results["runs"]) == ["mine", "other"]
    assert sorted(json.loads((tmp_path / "r.json").read_text())["runs"]) == ["mine", "other"]
    assert not list(tmp_path.glob(".r.json.tmp"))


def test_the_runs_section_names_each_runs_agents_wall_clock_and_card():
    """A grid run across several jobs mixes devices: each run's own card is in the table, not only the set of them."""
    results = {
        "runs": {
            "a": {"wall_s": 180.4, "card": "NVIDIA H100 80GB HBM3", "config": {"seeds": 6}},
            "b": {"wall_s": 1500.0, "card": "cpu", "config": {"seeds": 18}},
        }
    }
    assert study_results.runs_section(results) == [
        "",
        "| run | agents | wall-clock | card |",
        "|---|---|---|---|",
        "| `a` | 6 | 180 s | NVIDIA H100 80GB HBM3 |",
        "| `b` | 18 | 1500 s | cpu |",
    ]
    assert study_results.runs_section({"runs": {}}) == []
    results["runs"]["b"]["wall_note"] = "two calls"  # a run whose time is only partly known says so under the table
    assert study_results.runs_section(results)[-3:] == ["| `b` | 18 | 1500 s [1] | cpu |", "", "[1] `b`: two calls"]


def test_merge_brings_complete_runs_without_checkpoints_and_keeps_what_is_there(tmp_path, monkeypatch):
    """experiments.merge: another machine's runs join the committed study; the table is then rewritten with --no-run."""
    from experiments import merge, table2, table2_report

    src, dst = tmp_path / "src", tmp_path / "table2"
    monkeypatch.setattr(host_loop, "train", _fake_train(set(), []))
    harness.run_all(
        [("new", ["sac", "uniform", None, "static"], harness.PRESETS["smoke"].config())],
        src,
        "table2.json",
        progress=False,
    )
    (src / "new" / "checkpoints").mkdir()
    (src / "new" / "checkpoints" / "big").write_text("x")
    (src / "new" / "tensorboard").mkdir()
    (src / "new" / "tensorboard" / "events.out.tfevents.1").write_text("x")
    (src / "new" / "metrics.jsonl").write_text('{"episode": 1, "seed": 0, "accuracy": 0.5}\n')
    dst.mkdir()
    with study_results.locked_results(dst / "table2.json") as results:
        results["runs"]["old"] = {"key": ["x"], "summary": {}, "wall_s": 2.0, "card": "H", "config": {}}
    merge.main([str(src), str(dst)])
    runs = json.loads((dst / "table2.json").read_text())["runs"]
    assert sorted(runs) == ["new", "old"] and runs["old"]["card"] == "H"
    assert (dst / "new" / "summary.json").is_file() and not (dst / "new" / "checkpoints").exists()
    assert not (dst / "new" / "tensorboard").exists()
    assert not (dst / "new" / "metrics.jsonl").exists() and logger.read_metrics(dst / "new")["accuracy"].tolist() == [
        [0.5]
    ]  # gzipped
    assert merge.study_results.merge(src, dst, "table2.json") == []  # a second merge changes nothing
    with study_results.locked_results(dst / "table2.json") as results:  # a summary the table can show
        m = {"mean": 0.5, "std_over_seeds": 0.1}
        results["runs"]["new"]["summary"] = {"final_100": {"reward": m, "accuracy": m, "safe_rate": m}}
        del results["runs"]["old"]
        results["runs"]["new"]["config"]["env"]["backend"], results["runs"]["new"]["config"]["episodes"] = "mjx", 1000
        results["runs"]["new"]["config"]["env"]["fk"] = table2.PRESETS["paper"].fk
    monkeypatch.setattr(table2_report.plotting, "plot_runs", lambda *a, **k: None)
    table2.main(["--no-run", "--out", str(dst)])
    md = (dst / "table2.md").read_text()
    assert "--preset paper" in md and "| SAC | 0 ± 0 | 50.00 ± 10.00 % |" in md and "| `new` | 2 |" in md
    assert "--fk" not in md  # the preset's own
    with study_results.locked_results(dst / "table2.json") as results:
        results["runs"]["new"]["config"]["env"]["fk"] = "kernel"
    table2.main(["--no-run", "--out", str(dst)])
    assert "Made by `python -m experiments.table2 --preset paper --fk kernel`." in (dst / "table2.md").read_text()
    with pytest.raises(SystemExit):  # a results file that is not there: one line, exit 2
        merge.main([str(tmp_path / "nowhere"), str(dst)])
    with pytest.raises(SystemExit):  # --no-run with nothing to write from
        table2.main(["--no-run", "--out", str(tmp_path / "empty")])


def test_a_run_listed_without_its_folder_is_refused_before_anything_is_written(tmp_path):
    src, dst = tmp_path / "src", tmp_path / "dst"
    src.mkdir(), dst.mkdir()
    (src / "r.json").write_text(
        json.dumps({"runs": {"gone": {"key": [], "summary": {}, "wall_s": 1, "card": "c", "config": {}}}})
    )
    with pytest.raises(FileNotFoundError, match="gone"):
        study_results.merge(src, dst, "r.json")
    assert study_results.read_results(dst, "r.json") == {"runs": {}} and not (dst / "r.json").exists()


def test_a_resumed_run_counts_its_earlier_calls_wall_clock(tmp_path, monkeypatch):
    """A run cut at a job's end and resumed in the next reports both calls' time, or says it cannot."""
    cfg = harness.PRESETS["smoke"].config()
    for name, earlier in (("known", 100.0), ("unknown", None)):

        def train(c, run_dir, earlier=earlier, **kw):
            pathlib.Path(run_dir).mkdir(parents=True, exist_ok=True)
            (pathlib.Path(run_dir) / "summary.json").write_text("{}")
            return {"final_100": {}, "wall_s_earlier": earlier}

        monkeypatch.setattr(host_loop, "train", train)
        harness.run_all([(name, [name], cfg)], tmp_path, "r.json", progress=False)
    runs = study_results.read_results(tmp_path, "r.json")["runs"]
    assert 100.0 <= runs["known"]["wall_s"] < 110.0 and "wall_note" not in runs["known"]
    assert runs["unknown"]["wall_s"] < 10.0 and "the last call's time only" in runs["unknown"]["wall_note"]


def test_lockstep_trains_the_runs_left_in_one_program_and_counts_its_time_once(tmp_path, monkeypatch):
    """--lockstep: the grid's runs still to do go to lockstep_grid.train_lockstep together; a group that raises
    is marked failed and the next call runs its runs one by one, each with its own error."""
    cfg = harness.PRESETS["paper"].config()
    named = [("a", ["a"], cfg), ("b", ["b"], cfg), ("c", ["c"], cfg)]
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "summary.json").write_text("{}")
    with study_results.locked_results(tmp_path / "r.json") as results:  # c is complete already
        results["runs"]["c"] = {"key": ["c"], "summary": {}, "wall_s": 5.0, "card": "x", "config": {}}
    groups = []

    def train_lockstep(configs, outs, resume, **kw):
        groups.append([pathlib.Path(o).name for o in outs])
        if kw.get("fail"):
            raise RuntimeError("boom")
        for o in outs:
            (pathlib.Path(o)).mkdir(parents=True, exist_ok=True)
            (pathlib.Path(o) / "summary.json").write_text("{}")
        return [{"final_100": {}, "wall_s_earlier": 0.0} for _ in outs]

    monkeypatch.setattr(lockstep_grid, "train_lockstep", lambda *a, **k: train_lockstep(*a, fail=True, **k))
    calls = []
    monkeypatch.setattr(host_loop, "train", _fake_train({"a"}, calls))
    results = harness.run_all(named, tmp_path, "r.json", progress=False, lockstep=True)
    assert groups == [["a", "b"]] and calls == [] and sorted(study_results.failures(results)) == ["a", "b"]
    assert "in lockstep with 1 others): boom" in study_results.failures(results)["a"]["error"]
    results = harness.run_all(named, tmp_path, "r.json", progress=False, lockstep=True)  # failed ones run alone now
    assert [pathlib.Path(c).name for c in calls] == ["a", "b"] and list(study_results.failures(results)) == ["a"]
    monkeypatch.setattr(lockstep_grid, "train_lockstep", train_lockstep)
    monkeypatch.setattr(host_loop, "train", _fake_train(set(), calls))
    for n in ("a", "b"):  # start the two again, together
        (tmp_path / n / "summary.json").unlink(missing_ok=True)
    with study_results.locked_results(tmp_path / "r.json") as results:
        results["runs"].pop("b")
        results.pop("failed")
    results = harness.run_all(named, tmp_path, "r.json", progress=False, lockstep=True)
    assert groups[-1] == ["a", "b"] and results["runs"]["a"]["shared_with"] == ["a", "b"]
    assert results["runs"]["a"]["wall_s"] == results["runs"]["b"]["wall_s"]
    total = results["runs"]["a"]["wall_s"] + 5.0  # the group once, plus c
    assert study_results.wall_clock_line(results).startswith(f"3 runs, {total:.0f} s")
    assert ", one program of 2 runs |" in "\n".join(study_results.runs_section(results))


def test_table2_checkpoint_every_reaches_each_new_run_and_is_checked(tmp_path, monkeypatch, capsys):
    from experiments import table2

    seen = []

    def train(cfg, run_dir, **kw):
        seen.append(cfg.checkpoint_every)
        return _fake_train(set(), [])(cfg, run_dir, **kw)

    monkeypatch.setattr(host_loop, "train", train)
    table2.main(
        ["--preset", "smoke", "--out", str(tmp_path), "--only", "sac-uniform", "--quiet", "--checkpoint-every", "7"]
    )
    assert seen == [7]
    with pytest.raises(SystemExit):
        table2.main(["--preset", "smoke", "--out", str(tmp_path / "b"), "--checkpoint-every", "0"])
    assert "argument --checkpoint-every: must be a positive integer, got 0" in capsys.readouterr().err


def test_a_run_a_signal_stopped_is_flagged_stops_the_study_and_is_trained_by_the_next_call(tmp_path, monkeypatch):
    cfg = harness.PRESETS["smoke"].config()
    named = [("a", ["a"], cfg), ("b", ["b"], cfg)]
    calls = []

    def stopped(cfg, run_dir, **kw):
        calls.append(run_dir)
        pathlib.Path(run_dir).mkdir(parents=True, exist_ok=True)
        (pathlib.Path(run_dir) / "summary.json").write_text("{}")
        return {"final_100": {}, "interrupted": "SIGTERM", "episodes": 1}

    monkeypatch.setattr(host_loop, "train", stopped)
    results = harness.run_all(named, tmp_path, "r.json", progress=False)
    assert [c.rsplit("/", 1)[-1] for c in calls] == ["a"]  # b waits for the next call
    assert study_results.stopped_lines(results) == [
        "",
        f"- `a` stopped (SIGTERM) after episode 1 of {cfg.episodes}: its figures are its last 100 episodes of "
        "those; the study's command trains it again (from its checkpoint where one is kept)",
    ]
    calls.clear()
    monkeypatch.setattr(host_loop, "train", _fake_train(set(), calls))
    results = harness.run_all(named, tmp_path, "r.json", progress=False)
    assert [c.rsplit("/", 1)[-1] for c in calls] == ["a", "b"] and study_results.stopped_lines(results) == []
