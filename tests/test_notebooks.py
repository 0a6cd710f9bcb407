"""The ablation notebooks run end to end at the smoke size (their code cells executed in order, as
a script: no Jupyter kernel is needed), and experiments/figures.py's smoke preset does too."""

import json
import pathlib

import pytest

from experiments import ablations

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


@pytest.fixture(scope="module")
def shared_out(tmp_path_factory):
    # One output folder for all the notebooks: the runs two studies share are trained once.
    return tmp_path_factory.mktemp("ablations")


def test_every_study_has_a_notebook():
    assert sorted(p.stem for p in NOTEBOOKS) == sorted(ablations.STUDIES)


def test_ablations_only_refuses_a_word_that_matches_no_run(tmp_path, capsys):
    """pool_ratios' third run is named before the learned weights it needs are known, so --only finds it."""
    with pytest.raises(SystemExit) as exit_:
        ablations.main(["all", "--only", "fixed-learned", "no-such-run", "--out", str(tmp_path / "ab")])
    assert exit_.value.code == 2
    assert "--only 'no-such-run' matches none of the runs: sac-uniform-gsr-sweep-dynamic" in capsys.readouterr().err
    assert not (tmp_path / "ab").exists()


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_at_smoke_size(path, shared_out, monkeypatch, capsys):
    nb = json.loads(path.read_text())
    assert all(not c.get("outputs") for c in nb["cells"] if c["cell_type"] == "code"), (
        "commit notebooks without outputs"
    )
    monkeypatch.setenv("NETM_PRESET", "smoke")
    monkeypatch.setenv("NETM_OUT", str(shared_out))
    monkeypatch.chdir(path.parent)
    namespace = {"__name__": "__notebook__"}
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            exec(compile("".join(cell["source"]), f"{path.name}", "exec"), namespace)
    printed = capsys.readouterr().out
    assert f"# Ablation `{path.stem}`, preset `smoke`" in printed and "not run" not in printed
    assert (shared_out / f"{path.stem}.md").is_file() and (shared_out / f"{path.stem}.png").is_file()
    rows = [line for line in printed.splitlines() if line.startswith("| ") and "%" in line]
    assert len(rows) == len(namespace["result"]["runs"]) >= 2


def test_figures_smoke_writes_every_figure(tmp_path, monkeypatch):
    """experiments/figures.py end to end at the smoke size, GAIL left out (as NETM's fallback
    does; the pipeline has its own end-to-end test in test_gail.py): the two Figure 9 runs, the
    Figure 8 run continued from the OSR run's checkpoint, the counts and Figure 10's pairs."""
    from experiments import figures, study_results
    from netm_jax.gail import pipeline as gail_pipeline
    from netm_jax.logger import read_metrics

    monkeypatch.setattr(gail_pipeline, "for_run", lambda config, placeholder_demos=False: None)
    figures.main(["--preset", "smoke", "--out", str(tmp_path), "--eval-episodes", "3", "--quiet"])
    for name in ("figure8.png", "figure9.png", "figure10.png", "figure10_paths.npz", "figures.md"):
        assert (tmp_path / name).is_file(), name
    results = json.loads((tmp_path / "figures.json").read_text())
    assert results["runs"][figures.FIG8]["summary"]["episodes"] == 6  # 3x the smoke preset's 2 episodes
    # The continued run's first 4 episodes are the OSR run's, row for row.
    osr, fig8 = read_metrics(tmp_path / figures.run_name("osr")), read_metrics(tmp_path / figures.FIG8)
    assert all((fig8[k][:, :4] == osr[k]).all() for k in ("reward", "accuracy", "high_reward_share"))
    counts = results["collision_episodes"]
    assert counts["osr"]["training_episodes"] == 4 and counts["gsr"]["greedy_episodes"] == 3
    assert len(results["figure10_pairs"]) == 3
    assert "Figure 8: share of batch slots" in (tmp_path / "figures.md").read_text()
    assert results["figure8_share"]["0-500"]["mean"] == pytest.approx(float(fig8["high_reward_share"].mean()))
    # Merged elsewhere (no agents come): --no-run draws Figure 10 and the counts from the saved evaluation.

    merged = tmp_path / "merged"
    merged.mkdir()
    study_results.merge(tmp_path, merged, "figures.json")
    assert not list(merged.glob("*/agent.msgpack")) and (merged / "figure10_paths.npz").is_file()
    figures.main(["--no-run", "--out", str(merged), "--quiet"])
    assert (merged / "figure10.png").is_file()
    assert json.loads((merged / "figures.json").read_text())["collision_episodes"] == counts
    assert (merged / "figures.md").read_text().split("| reward | over training")[1] == (
        tmp_path / "figures.md"
    ).read_text().split("| reward | over training")[1]
    (merged / "figure10_paths.npz").unlink()
    with pytest.raises(SystemExit, match="need the runs' agents"):
        figures.main(["--no-run", "--out", str(merged), "--quiet"])
    # --no-run with only the OSR side in (a study run across several jobs): Figure 8's part, and what waits.
    del results["runs"][figures.run_name("gsr")]
    (tmp_path / "figures.json").write_text(json.dumps(results))
    (tmp_path / "figure8.png").unlink()
    figures.main(["--no-run", "--out", str(tmp_path), "--quiet"])
    md = (tmp_path / "figures.md").read_text()
    assert "Figures 9 and 10 wait for both" in md and "| 0-500 |" in md and (tmp_path / "figure8.png").is_file()


def test_figure10_pairs_are_collision_free_distinct_and_closest():
    import numpy as np

    from experiments import figures

    final = {
        "osr": {"accuracy": np.array([[0.8, 0.5, 0.9]]), "safe_rate": np.array([[1.0, 1.0, 0.9]])},
        "gsr": {"accuracy": np.array([[0.52, 0.81, 0.3]]), "safe_rate": np.array([[1.0, 1.0, 1.0]])},
    }
    pairs = figures.choose_pairs(final, 2)
    got = [(p["osr"]["episode"], p["gsr"]["episode"]) for p in pairs]
    assert got == [(0, 1), (1, 0)]  # 0.8~0.81 then 0.5~0.52; OSR's colliding episode 2 is never used


def test_paper_size_configs_are_valid():
    """Every run the paper-size studies start builds and passes validation (memory included)."""
    from experiments import figures, harness, table2

    paper = harness.PRESETS["paper"]
    cfgs = [c for _, _, c in table2.runs(paper, table2.ALPHAS["paper"])] + [c for _, _, c in figures.fig9_runs(paper)]
    for study in ablations.STUDIES:
        cfgs += [r[2] for _, r, _ in ablations.study_configs(study, paper, learned_weights=(0.5, 0.3, 0.2))]
    assert len(cfgs) == 8 + 2 + 5 + 5 + 12 + 2 + 3
    assert {c.episodes for c in cfgs} == {1000, 2000} and all(c.env.backend == "mjx" for c in cfgs)
    names = [r[0] for s in ablations.STUDIES for _, r, _ in ablations.study_configs(s, paper, (0.5, 0.3, 0.2))]
    assert (
        len(set(names)) == 1 + 2 + 2 + 2
    )  # both GSR studies are one swept run, local_repulsion two; the learned NETM run is shared
    gsr = ablations.gsr_run(paper)[2]
    assert gsr.seeds == 27 and gsr.groups() == 9 and [g["reward"] for g in gsr.group_labels()][:2] == [{}, {"c3": 0.0}]
    (local, _), (r2, _) = ablations.local_runs(paper)
    assert (
        local[2].seeds == 18
        and local[2].groups() == 6
        and local[2].group_labels()[-1]["reward"] == ablations.OSR_AS_GSR
    )
    assert r2[2].groups() == 6 and r2[2].group_labels()[2]["reward"]["phi"] == 0.05


def test_ablations_lockstep_needs_the_mjx_preset(capsys):
    with pytest.raises(SystemExit) as err:
        ablations.main(["netm_refresh", "--lockstep", "--preset", "smoke"])
    assert (
        err.value.code == 2 and "--lockstep runs the MJX backend; preset 'smoke' uses 'cpu'" in capsys.readouterr().err
    )
