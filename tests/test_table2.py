"""experiments/table2.py: the grid, its table beside the paper's values, and continuing a cut grid."""

import json

import pytest

from experiments import table2
from netm_jax.validation import ConfigError


def test_grid_has_every_method_scenario_and_per_alpha():
    names = [name for name, _, _ in table2.runs(table2.PRESETS["paper"], table2.ALPHAS["paper"])]
    assert len(names) == 2 * 4  # algos x (uniform, PER's sweep, ntm, netm), both scenarios a run
    assert names[-2:] == ["ddpg-netm-osr-both", "sac-netm-osr-both"]  # the longest last
    cfgs = {name: cfg for name, _, cfg in table2.runs(table2.PRESETS["paper"], table2.ALPHAS["paper"])}
    c = cfgs["sac-netm-osr-both"]
    assert (
        cfgs["sac-uniform-osr-both"].scenario_sweep == ("static", "dynamic") and cfgs["sac-uniform-osr-both"].seeds == 6
    )
    assert (c.episodes, c.seeds, c.num_envs, c.updates_per_step, c.env.reward.name, c.replay.capacity) == (
        1000,
        6,
        1,
        1,
        "osr",
        1_000_000,
    )
    assert c.scenario_sweep == ("static", "dynamic") and c.gail.demos == ""
    per = cfgs["ddpg-per-sweep-osr-both"]
    assert per.replay.alpha_per_sweep == (0.4, 0.6, 0.8) and per.seeds == 18 and per.groups() == 6
    # --reward-set: the same constants in every run, read back from the saved configs.
    phi = [
        cfg for _, _, cfg in table2.runs(table2.PRESETS["paper"], table2.ALPHAS["paper"], {"phi": 0.05, "delta": 8.0})
    ]
    assert {(c.env.reward.phi, c.env.reward.delta) for c in phi} == {(0.05, 8.0)}
    from netm_jax import config_io

    saved = {"runs": {"a": {"config": config_io.to_dict(phi[0])}, "b": {"config": config_io.to_dict(phi[1])}}}
    assert table2.reward_changes_of(saved) == {"phi": 0.05, "delta": 8.0}
    saved["runs"]["b"]["config"] = config_io.to_dict(cfgs["sac-netm-osr-both"])
    with pytest.raises(ConfigError, match="the runs' reward constants differ"):
        table2.reward_changes_of(saved)


def test_dynamics_reaches_every_run_and_a_folder_holds_one():
    """--dynamics physics (the physics grid): every run's env, the NETM run's expert and generator
    env with it (they are made from the run's env config); read back from the saved configs."""
    import dataclasses

    from netm_jax import config_io

    kin = [cfg for _, _, cfg in table2.runs(table2.PRESETS["paper"], table2.ALPHAS["paper"])]
    phys = [
        cfg
        for _, _, cfg in table2.runs(
            dataclasses.replace(table2.PRESETS["paper"], dynamics="physics"), table2.ALPHAS["paper"]
        )
    ]
    assert {c.env.dynamics for c in kin} == {"kinematic"} and {c.env.dynamics for c in phys} == {"physics"}
    assert [
        dataclasses.replace(c, env=c.env.replace(dynamics="kinematic")) for c in phys
    ] == kin  # nothing else differs
    saved = {"runs": {n: {"config": config_io.to_dict(c)} for n, c in zip("ab", phys)}}
    assert table2.dynamics_of(saved) == "physics" and table2.dynamics_of({"runs": {}}) is None
    saved["runs"]["b"]["config"] = config_io.to_dict(kin[1])
    with pytest.raises(ConfigError, match="the runs' env dynamics differ"):
        table2.dynamics_of(saved)


def test_fk_reaches_every_run_it_makes(monkeypatch):
    """--fk kernel: the runs made now get the env's kinematics implementation (and nothing else changes)."""
    seen = {}
    monkeypatch.setattr(
        table2.harness, "run_all", lambda named, *a, **k: seen.update(cfgs=[c for _, _, c in named]) or {"runs": {}}
    )
    table2.run_grid("paper", None, fk="kernel")
    assert {c.env.fk for c in seen["cfgs"]} == {"kernel"}
    table2.run_grid("paper", None)
    assert {c.env.fk for c in seen["cfgs"]} == {table2.PRESETS["paper"].fk}


def test_fk_is_read_back_from_the_saved_configs():
    """The table's "Made by" line names --fk where every run was made with one other than the preset's."""
    import dataclasses

    from netm_jax import config_io

    cfgs = [
        cfg
        for _, _, cfg in table2.runs(dataclasses.replace(table2.PRESETS["paper"], fk="kernel"), table2.ALPHAS["paper"])
    ]
    saved = {"runs": {n: {"config": config_io.to_dict(c)} for n, c in zip("ab", cfgs)}}
    assert table2.fk_of(saved) == "kernel" and table2.fk_of({"runs": {}}) is None
    saved["runs"]["b"]["config"] = config_io.to_dict(cfgs[1].replace(env=cfgs[1].env.replace(fk="mjx")))
    assert table2.fk_of(saved) is None  # mixed: a grid resumed with another --fk


def test_only_with_a_word_that_matches_no_run_is_refused(tmp_path, capsys):
    """The runs sweep both scenarios in one program (``-both``): ``--only dynamic``, once the help's
    example, matched nothing, trained nothing and wrote an empty table."""
    with pytest.raises(SystemExit) as exit_:
        table2.main(["--preset", "smoke", "--only", "sac-netm", "dynamic", "--out", str(tmp_path / "t2")])
    assert exit_.value.code == 2
    assert "--only 'dynamic' matches none of the runs: ddpg-uniform-osr-both" in capsys.readouterr().err
    assert not (tmp_path / "t2").exists()


def test_smoke_grid_runs_writes_the_table_and_skips_finished_runs(tmp_path, capsys):
    only = ["sac-per-sweep-osr-both"]
    table2.main(["--preset", "smoke", "--out", str(tmp_path), "--only", *only, "--quiet"])
    results = json.loads((tmp_path / "table2.json").read_text())
    assert sorted(results["runs"]) == ["sac-per-sweep-osr-both"]
    md = (tmp_path / "table2.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| PER-SAC |"))  # each scenario's best alpha
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert "%" in cells[2] and cells[4:7] == ["-596", "63.26 %", "99.82 %"]  # ours beside the paper's, scenario 1
    assert "%" in cells[8] and cells[10:13] == ["-808", "50.26 %", "99.65 %"]  # and scenario 2, from the same run
    for scenario in ("static", "dynamic"):  # the sweep: 2 scenarios x 2 alphas, one run
        assert f"| PER-SAC | {scenario} | 0.4 |" in md and f"| PER-SAC | {scenario} | 0.8 |" in md
    assert "| NETM-SAC | not run" in md and "| SAC | not run" in md
    assert (tmp_path / "figure6_scenario1.png").is_file() and (tmp_path / "figure7_scenario2.png").is_file()
    stamp = (tmp_path / "sac-per-sweep-osr-both" / "summary.json").stat().st_mtime_ns
    table2.main(["--preset", "smoke", "--out", str(tmp_path), "--only", *only, "--quiet"])  # nothing left to run
    assert (tmp_path / "sac-per-sweep-osr-both" / "summary.json").stat().st_mtime_ns == stamp
    # Other reward constants into a folder of default-constant runs: refused before anything runs.
    with pytest.raises(SystemExit) as err:
        table2.main(["--preset", "smoke", "--out", str(tmp_path), "--reward-set", "phi=0.05", "--quiet"])
    assert err.value.code == 2
    with pytest.raises(SystemExit) as err:  # physics runs into a folder of kinematic ones: refused too
        table2.main(["--preset", "smoke", "--out", str(tmp_path), "--dynamics", "physics", "--quiet"])
    assert err.value.code == 2
    assert "holds runs made with dynamics 'kinematic'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as err:  # the sibling compiles a lockstep program: without --lockstep there is none
        table2.main(["--preset", "smoke", "--out", str(tmp_path), "--precompile", "--quiet"])
    assert err.value.code == 2
    assert (tmp_path / "sac-per-sweep-osr-both" / "summary.json").stat().st_mtime_ns == stamp


def test_seeds_and_sets_reach_the_runs_they_name_and_a_folder_holds_one_grid(tmp_path, capsys):
    """--set applies to the runs --only selects (a field only NTM and NETM take: replay.pool_prior), --seeds to
    every cell; a folder made with other flags is refused before anything trains."""
    import dataclasses

    ten = dataclasses.replace(table2.PRESETS["paper"], seeds=10)
    cfgs = {
        n: c for n, _, c in table2.runs(ten, table2.ALPHAS["paper"], None, ["replay.pool_prior=size"], ["ntm", "netm"])
    }
    assert {n for n, c in cfgs.items() if c.replay.pool_prior == "size"} == {
        "ddpg-ntm-osr-both",
        "sac-ntm-osr-both",
        "ddpg-netm-osr-both",
        "sac-netm-osr-both",
    }
    assert cfgs["sac-uniform-osr-both"].seeds == 20 and cfgs["sac-per-sweep-osr-both"].seeds == 60
    with pytest.raises(SystemExit):
        table2.main(["--preset", "smoke", "--set", "replay.pool_prior=size", "--out", str(tmp_path / "a")])
    assert "replay.pool_prior='size' sets where learned pool weights start" in capsys.readouterr().err
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "table2.json").write_text(
        json.dumps({"runs": {"x": {}}, "sets": ["env.success_rule=hold_to_end"]})
    )
    with pytest.raises(SystemExit):
        table2.main(["--preset", "smoke", "--out", str(tmp_path / "b")])
    assert "holds runs made with --seeds None and --set ['env.success_rule=hold_to_end']" in capsys.readouterr().err
