"""experiments/table2.py: the grid, its table beside the paper's values, and continuing a cut grid."""

import json

from experiments import table2


def test_grid_has_every_method_scenario_and_per_alpha():
    names = [name for name, _, _ in table2.runs(table2.PRESETS["paper"])]
    assert len(names) == 2 * 2 * (3 + 3)  # scenarios x algos x (ntm, netm, uniform + 3 PER alphas)
    cfgs = {name: cfg for name, _, cfg in table2.runs(table2.PRESETS["paper"])}
    c = cfgs["sac-netm-osr-dynamic"]
    assert (c.episodes, c.seeds, c.num_envs, c.updates_per_step, c.env.reward.name, c.replay.capacity) == (1000, 3, 1, 1, "osr", 1_000_000)
    assert cfgs["ddpg-per-a0.8-osr-static"].replay.alpha_per == 0.8


def test_smoke_grid_runs_writes_the_table_and_skips_finished_runs(tmp_path):
    only = ["sac-uniform-osr-static", "sac-per-a0.6-osr-static"]
    table2.main(["--preset", "smoke", "--out", str(tmp_path), "--only", *only, "--quiet"])
    results = json.loads((tmp_path / "table2.json").read_text())
    assert sorted(results["runs"]) == ["sac-per-a0.6-osr-static", "sac-uniform-osr-static"]
    md = (tmp_path / "table2.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| SAC |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[4:7] == ["-701", "61.43 %", "99.88 %"] and cells[7:10] == ["not run"] * 3  # ours (static) beside the paper's
    assert "| PER-SAC | " in md and "| PER-SAC | static | 0.6 |" in md  # the best-of row and the sweep
    assert "| NETM-SAC | not run" in md
    assert (tmp_path / "figure6_scenario1.png").is_file() and not (tmp_path / "figure7_scenario2.png").exists()
    stamp = (tmp_path / "sac-uniform-osr-static" / "summary.json").stat().st_mtime_ns
    table2.main(["--preset", "smoke", "--out", str(tmp_path), "--only", "sac-uniform", "--quiet"])  # nothing left to run
    assert (tmp_path / "sac-uniform-osr-static" / "summary.json").stat().st_mtime_ns == stamp
