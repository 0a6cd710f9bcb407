"""experiments.robustness at smoke size on the committed CPU policy: every policy and the expert at every level,
the same episodes for every policy, intervals, one plot per axis, bad axes refused in one line."""

import json
import pathlib

import numpy as np
import pytest

from experiments import robustness
from netm_jax import evaluate, trained

ROOT = pathlib.Path(__file__).resolve().parents[1]
POLICY = ROOT / "experiments" / "results" / "after_training" / "sac-dynamic-cpu.npz"
RANDOMISED = ROOT / "experiments" / "results" / "robustness" / "sac-dr-dynamic-cpu.npz"  # trained with perturbations


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("robustness")
    robustness.main(
        [f"A={POLICY}", f"B={POLICY}", "--out", str(out), "--episodes", "1", "--backend", "cpu"]
        + ["--set", "env.episode_length=12", "--axes", "action_delay=0,3", "cube_count=3,5"]
    )
    return out, json.loads((out / "robustness.json").read_text())


def test_every_policy_and_the_expert_at_every_level(study):
    out, s = study
    assert list(s["axes"]) == ["action_delay", "cube_count"]
    for axis in s["axes"].values():
        assert len(axis["levels"]) == 2 and set(axis["results"]) == {"A", "B", "expert"}
        for r in axis["results"].values():
            assert set(r) == {"accuracy", "safe_rate", "success"}
            assert np.asarray(r["accuracy"]).shape == (2, 2)  # levels x the policy's two seeds
    assert s["axes"]["cube_count"]["sets"][1] == ["env.n_obstacles=5", "env.observed_obstacles=3"]
    for name in ("robustness.md", "axis_action_delay.png", "axis_cube_count.png"):
        assert (out / name).stat().st_size > 0
    md = (out / "robustness.md").read_text()
    assert "| 3 | expert |" in md and md.count("| A |") == 4


def test_the_same_episodes_for_every_policy_and_levels_that_change_them(study):
    _, s = study
    for axis in s["axes"].values():
        assert axis["results"]["A"] == axis["results"]["B"]
    # A delay of three steps changes what the expert does; the nominal level is the unperturbed episode.
    delay = s["axes"]["action_delay"]["results"]["expert"]
    nominal = s["axes"]["cube_count"]["results"]["expert"]
    assert delay["accuracy"][0] == nominal["accuracy"][0]
    assert delay["accuracy"][1] != delay["accuracy"][0]


def test_a_policy_trained_with_perturbations_is_measured_without_them():
    short = ["env.episode_length=12"]
    measured = robustness.measure({"D": str(RANDOMISED)}, {"action_delay": (0,)}, 1, "cpu", sets=short)
    nominal = evaluate.rollouts(str(RANDOMISED), 1, "cpu", sets=[*robustness.NOMINAL, *short])[1]
    as_trained = evaluate.rollouts(str(RANDOMISED), 1, "cpu", sets=short)[1]
    got = measured["action_delay"]["results"]["D"]["accuracy"][0]
    assert got == np.asarray(nominal["accuracy"]).mean(axis=1).tolist()
    assert trained.config_of(trained.policy_of(str(RANDOMISED))).env.randomise_perturbations
    assert not np.array_equal(nominal["episode_reward"], as_trained["episode_reward"])


@pytest.mark.parametrize(
    "axes, message",
    [
        (["speed"], "--axes 'speed' is not one of position_noise"),
        (["action_delay=one"], "levels must be numbers"),
        (["cube_count=2"], "the policies observe 3 cubes"),
    ],
)
def test_bad_axes_are_refused_in_one_line(tmp_path, axes, message):
    with pytest.raises(SystemExit) as err:
        robustness.main([f"A={POLICY}", "--out", str(tmp_path), "--episodes", "1", "--backend", "cpu", "--axes", *axes])
    assert message in str(err.value) and "\n" not in str(err.value)
    assert not (tmp_path / "robustness.json").exists()
