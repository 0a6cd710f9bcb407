"""experiments/table2.py: the grid, its table beside the paper's values, and continuing a cut grid."""

import json

from experiments import table2


def test_grid_has_every_method_scenario_and_per_alpha():
    names = [name for name, _, _ in table2.runs(table2.PRESETS["paper"], table2.ALPHAS["paper"])]
    assert len(names) == 2 * 2 * 4  # scenarios x algos x (ntm, netm, uniform, PER's sweep as one run)
    cfgs = {name: cfg for name, _, cfg in table2.runs(table2.PRESETS["paper"], table2.ALPHAS["paper"])}
    c = cfgs["sac-netm-osr-dynamic"]
    assert (c.episodes, c.seeds, c.num_envs, c.updates_per_step, c.env.reward.name, c.replay.capacity) == (1000, 3, 1, 1, "osr", 1_000_000)
    per = cfgs["ddpg-per-sweep-osr-static"]
    assert per.replay.alpha_per_sweep == (0.4, 0.6, 0.8) and per.seeds == 9 and per.groups() == 3


def test_smoke_grid_runs_writes_the_table_and_skips_finished_runs(tmp_path):
    only = ["sac-per-sweep-osr-static"]
    table2.main(["--preset", "smoke", "--out", str(tmp_path), "--only", *only, "--quiet"])
    results = json.loads((tmp_path / "table2.json").read_text())
    assert sorted(results["runs"]) == ["sac-per-sweep-osr-static"]
    md = (tmp_path / "table2.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| PER-SAC |"))  # the best (only) alpha's row
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert "%" in cells[2] and cells[4:7] == ["-596", "63.26 %", "99.82 %"] and cells[7:10] == ["not run"] * 3  # ours beside the paper's
    assert "| PER-SAC | static | 0.4 |" in md and "| PER-SAC | static | 0.8 |" in md  # the sweep, one run
    assert "| NETM-SAC | not run" in md and "| SAC | not run" in md
    assert (tmp_path / "figure6_scenario1.png").is_file() and not (tmp_path / "figure7_scenario2.png").exists()
    stamp = (tmp_path / "sac-per-sweep-osr-static" / "summary.json").stat().st_mtime_ns
    table2.main(["--preset", "smoke", "--out", str(tmp_path), "--only", *only, "--quiet"])  # nothing left to run
    assert (tmp_path / "sac-per-sweep-osr-static" / "summary.json").stat().st_mtime_ns == stamp
