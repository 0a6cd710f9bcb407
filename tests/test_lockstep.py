"""Runs in one program (netm_jax.lockstep): each run's agents train as in a program of their own."""

import pathlib
import pickle
import subprocess
import sys

import numpy as np
import pytest

from netm_jax import lockstep, lockstep_grid
from netm_jax.agents.config import AgentConfig
from netm_jax.replay import ReplayConfig
from netm_jax.validation import ConfigError
from test_train import tiny  # the same tiny run (chain FK, MJX backend by default)


# Two runs that differ in everything but the environment: algorithm, replay mechanism, seeds, and
# the second sweeps both scenarios (its agents' resets take their group's scenario).
A = tiny(seeds=2)
B = tiny(
    agent=AgentConfig(algo="ddpg", hidden=(16,)),
    replay=ReplayConfig(name="per", capacity=200),
    seeds=4,
    scenario_sweep=("static", "dynamic"),
)
# A third run with A's algorithm and settings but its own replay and seed count: its agents act and
# update in one batch with A's (lockstep.share_groups), though B's agents sit between them.
C = tiny(replay=ReplayConfig(name="per", capacity=200), seeds=3)
SCRIPT = pathlib.Path(__file__).with_name("lockstep_runs.py")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The three runs through the host loop (cut after one episode, then resumed), and B and C each
    in a program of their own (each MJX compile costs a minute on CI's CPU: this is the fewest that
    test it). B's agents sit after A's in the shared batch, so a slicing or key mix-up between runs
    shows in B. In a fresh process at LLVM's optimisation level 1 (tests/lockstep_runs.py says why)."""
    tmp = tmp_path_factory.mktemp("lockstep")
    out = subprocess.run([sys.executable, str(SCRIPT), str(tmp)], capture_output=True, text=True, timeout=1200)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-5000:]
    with open(tmp / "result.pkl", "rb") as f:
        return pickle.load(f)


def test_progress_says_where_the_setup_time_went(runs):
    (_, _, log), _, _ = runs
    setup = next(line for line in log.splitlines() if line.startswith("lockstep: setup "))
    assert "run folders: a " in setup and ", b " in setup and "GAIL pre-fill" in setup
    chunks = [line for line in log.splitlines() if line.startswith("lockstep: episode ")]
    assert chunks and "first chunk" in chunks[0] and all("first chunk" not in line for line in chunks[1:])
    # The sibling's program served every chunk (its episodes are checked against the runs alone below).
    assert "precompile: used (" in log and "compile_s" in log and "NOT used" not in log and "a later call" not in log, (
        log
    )


def test_each_run_trains_as_in_a_program_of_its_own(runs):
    """B alone in its group, C sharing one act and one update with A: each as in a program of its own."""
    _, (m_a, m_b, m_c), alone = runs
    for m, cfg in ((m_a, A), (m_b, B), (m_c, C)):
        assert m["accuracy"].shape == (cfg.seeds, cfg.episodes)
        assert m["updates"].sum() > 0  # learned, not only stepped
    for name, m, ref in (("B", m_b, alone[0]), ("C", m_c, alone[1])):
        for k in (
            "reward",
            "accuracy",
            "safe_rate",
            "critic_loss",
            "actor_loss",
            "temperature",
            "updates",
            "per_max_priority",
        ):
            if k in ref:
                np.testing.assert_allclose(m[k], ref[k], rtol=1e-4, atol=1e-5, err_msg=f"{name}: {k}")


def test_runs_of_one_algorithm_share_their_act_and_update():
    from netm_jax.learner import make_learner

    learners = [
        make_learner(c, 40) for c in (A, B, C, tiny(batch_size=4), tiny(agent=AgentConfig(algo="sac", hidden=(8,))))
    ]
    assert lockstep.share_groups(learners) == [[0, 2], [1], [3], [4]]


def test_train_lockstep_cuts_and_resumes_like_train(runs, tmp_path):
    (first, last, _), _, _ = runs
    assert [s["episodes"] for s in first] == [1] * 3 and [s["episodes"] for s in last] == [
        A.episodes,
        B.episodes,
        C.episodes,
    ]
    assert all(s["wall_s_earlier"] > 0 for s in last)  # the first call's time, carried over
    with pytest.raises(ConfigError, match="episodes differ"):
        lockstep_grid.train_lockstep(
            [A, B.replace(episodes=4)], [str(tmp_path / "c"), str(tmp_path / "d")], [False, False], progress=False
        )


def test_runs_that_do_not_share_an_environment_are_refused():
    with pytest.raises(ConfigError, match="env.episode_length"):
        lockstep.make_lockstep([A, tiny(env=A.env.replace(episode_length=7))])
    with pytest.raises(ConfigError, match="num_envs=2"):
        lockstep.make_lockstep([A, tiny(num_envs=2)])
    with pytest.raises(ConfigError, match="at least one config"):
        lockstep.make_lockstep([])

    with pytest.raises(ConfigError, match="reward_sweep constants differ"):
        lockstep.make_lockstep([A, tiny(seeds=2, reward_sweep=({}, {"c3": 0.0}))])


def test_train_lockstep_refuses_a_folder_before_any_run_starts(tmp_path):
    """The third folder holds a run: the first two are not made (nor, with --overwrite, replaced)."""
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "config.json").write_text("{}")
    outs = [str(tmp_path / n) for n in "abc"]
    with pytest.raises(ConfigError, match="already holds a run"):
        lockstep_grid.train_lockstep([A, A, A], outs, [False] * 3, progress=False)
    with pytest.raises(ConfigError, match="holds no run"):
        lockstep_grid.train_lockstep([A, A], outs[:2], [False, True], progress=False)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_the_gail_schedule_of_runs_in_one_program():
    """Only NETM runs that refresh get GAIL rounds between blocks: one with gail.every = 0 (the
    netm_refresh ablation) keeps to its pre-fill, as in a program of its own."""
    from netm_jax.gail.config import GailConfig
    from netm_jax.lockstep_grid import lockstep_gail_schedule

    def netm(every):
        return tiny(replay=ReplayConfig(name="netm", capacity=200), gail=GailConfig(every=every, prefill=16))

    pipe = object()  # any pipeline: the schedule reads only whether a run has one
    assert lockstep_gail_schedule([netm(10), netm(0), A], [pipe, pipe, None]) == (10, {0})
    assert lockstep_gail_schedule([A, A], [None, None]) == (0, set())
    with pytest.raises(ConfigError, match=r"gail.every differ \(\[5, 10\]\)"):
        lockstep_gail_schedule([netm(10), netm(5)], [pipe, pipe])


def test_a_run_folder_times_its_set_up_parts(tmp_path):
    """RunFolder keeps the seconds of its set-up's slow parts (NETM's demonstrations, the initial
    state), which train_lockstep prints for a NETM folder (benchmarks/table2_grid.py reads the line)."""
    from netm_jax.run_folder import RunFolder

    folder = RunFolder(tiny(backend="cpu"), str(tmp_path / "r"), progress=False)
    try:
        assert set(folder.setup_parts) == {"demonstrations", "initial_state"}
        assert all(s >= 0 for s in folder.setup_parts.values())
    finally:
        folder.close()
