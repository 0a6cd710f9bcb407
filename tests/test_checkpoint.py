"""Checkpoint and resume: 2N episodes straight equal N + resume + N, bitwise on CPU."""

import json
import pathlib

import numpy as np
import pytest

from netm_jax import envs, host_loop
from netm_jax.agents.config import AgentConfig
from netm_jax.gail.config import GailConfig
from netm_jax.run_folder import NonFiniteError
from netm_jax.replay import ReplayConfig
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError

# A manager left open, or a restore that failed midway, shows up as orbax coroutines or event loops
# collected later: here that fails the test instead of printing a warning in CI.
pytestmark = pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")


def _cfg(episodes, replay="per", cpu_loop="host"):
    env = envs.make_config("static", "osr", "cpu", dynamics="kinematic", episode_length=5, success_window=2)
    return TrainConfig(
        env=env,
        agent=AgentConfig(hidden=(16,)),
        replay=ReplayConfig(name=replay, capacity=100),
        episodes=episodes,
        seeds=2,
        batch_size=8,
        warmup_steps=6,
        chunk_episodes=1,
        checkpoint_every=2,
        cpu_loop=cpu_loop,
    )


def _rows(d):
    return [json.loads(line) for line in (pathlib.Path(d) / "metrics.jsonl").read_text().splitlines()]


# "jit": the cpu backend's jitted loop, whose calls' programs ("never" in episode 1, "always" after) the
# resumed run's schedule must pick as the straight run's did.
@pytest.mark.parametrize("replay, loop", [("per", "host"), ("ntm", "host"), ("per", "jit")])
def test_straight_equals_stop_and_resume(tmp_path, replay, loop):
    host_loop.train(_cfg(4, replay, loop), str(tmp_path / "straight"), progress=False)
    cut = tmp_path / "cut"
    if replay == "per":  # the same run stopped after 2 episodes (checkpointed), then resumed
        host_loop.train(_cfg(4, replay, loop), str(cut), progress=False, stop_after=2)
    else:  # a finished 2-episode run, extended to 4 (NTM has no schedule that depends on the length)
        host_loop.train(_cfg(2, replay), str(cut), progress=False)
        with pytest.raises(ConfigError, match="episodes=1 is below the 2 episodes .* allowed >= 2"):
            host_loop.train(None, str(cut), progress=False, resume=True, episodes=1)
    assert len(_rows(cut)) == 4  # 2 episodes x 2 seeds
    with open(cut / "metrics.jsonl", "a") as f:
        f.write('{"episode": 3, "seed": 0, "rew')  # a line cut short by a kill is dropped on resume
    before = json.loads((cut / "wall.json").read_text())["elapsed_s_at_episode"]
    assert set(before) == {"2"} and before["2"] > 0
    summary = host_loop.train(None, str(cut), progress=False, resume=True, episodes=4 if replay == "ntm" else None)
    # The run's wall-clock goes on from where the resumed checkpoint left it.
    assert summary["wall_s_earlier"] == before["2"]
    after = json.loads((cut / "wall.json").read_text())["elapsed_s_at_episode"]
    assert after["2"] == before["2"] < after["4"]
    assert json.loads((cut / "config.json").read_text())["episodes"] == 4
    # Bitwise at any optimisation level: the resumed run's schedule starts where the straight run's
    # was (cpu_loop.keep_schedule reads the restored replay's size), so both call the same learner programs.
    assert _rows(cut) == _rows(tmp_path / "straight")
    assert (cut / "agent.msgpack").read_bytes() == (tmp_path / "straight" / "agent.msgpack").read_bytes()


def test_resume_refuses_a_mismatched_checkpoint(tmp_path):
    host_loop.train(_cfg(2), str(tmp_path / "r"), progress=False)
    saved = json.loads((tmp_path / "r" / "config.json").read_text())
    # Buffers smaller than what the checkpoint holds (2 episodes of 5 steps a seed): refused, not cut.
    saved["replay"]["capacity"] = 8
    (tmp_path / "r" / "config.json").write_text(json.dumps(saved))
    with pytest.raises(
        ConfigError, match=r"the checkpoint's replay holds 10 transitions, more than this config's buffers of 8"
    ):
        host_loop.train(None, str(tmp_path / "r"), progress=False, resume=True)
    saved["replay"]["capacity"], saved["agent"]["hidden"] = 100, [8]  # other shapes than the checkpoint holds
    (tmp_path / "r" / "config.json").write_text(json.dumps(saved))
    with pytest.raises(
        ConfigError,
        match=r"does not match this run's config: agent\.\S+ is float32\[2, 16.*\] in the checkpoint, "
        r"float32\[2, 8.*\] for this config",
    ):
        host_loop.train(None, str(tmp_path / "r"), progress=False, resume=True)
    saved["agent"]["hidden"], saved["replay"]["name"] = [16], "uniform"  # PER's sum-tree is not in a uniform buffer
    (tmp_path / "r" / "config.json").write_text(json.dumps(saved))
    with pytest.raises(ConfigError, match=r"does not match this run's config: replay\.\S+ is in only the checkpoint"):
        host_loop.train(None, str(tmp_path / "r"), progress=False, resume=True)


def test_resume_without_a_run(tmp_path):
    (tmp_path / "r").mkdir()
    with pytest.raises(ConfigError, match="holds no run"):
        host_loop.train(None, str(tmp_path / "r"), progress=False, resume=True)


def test_a_full_output_folder_is_refused_before_training(tmp_path, monkeypatch):
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**9, 10**9 - 1000, 1000))
    with pytest.raises(ConfigError, match=r"has 0.00 GiB free; 3 checkpoints of this run .* need about"):
        host_loop.train(_cfg(2), str(tmp_path / "r"), progress=False)
    assert not (tmp_path / "r" / "metrics.jsonl").exists()
    # Nor does the folder "hold a run" afterwards: the same command, with space, needs no --overwrite.
    assert not (tmp_path / "r" / "config.json").exists() and not (tmp_path / "r" / "checkpoints").exists()


def test_nan_in_one_seed_is_caught_and_reported(tmp_path):
    cfg = _cfg(4).replace(debug_nan_seed=1, debug_nan_episode=3)
    with pytest.raises(
        NonFiniteError, match="non-finite reward in seed 1 at episode 3; last good checkpoint: episode 2"
    ):
        host_loop.train(cfg, str(tmp_path / "r"), progress=False)
    diag = json.loads((tmp_path / "r" / "diagnostic.json").read_text())
    assert (diag["seed"], diag["episode"], diag["quantity"]) == (1, 3, "reward")
    rows = _rows(tmp_path / "r")
    seed0 = [r for r in rows if r["seed"] == 0]
    assert len(seed0) == 3 and all(r["nonfinite_reward"] == 0 and r["nonfinite_loss"] == 0 for r in seed0)
    assert all(r == r for row in seed0 for r in row.values())  # no NaN anywhere in the healthy seed
    assert sorted(p.name for p in (tmp_path / "r" / "checkpoints").iterdir() if p.name.isdigit()) == ["2"]


def test_a_sweep_run_equals_one_run_per_group(tmp_path):
    """scenario_sweep x replay.alpha_per_sweep: 2 scenarios x 2 alphas x 1 seed in one vmapped run,
    against runs of their own for two of the groups (same seeds); equal to float rounding
    (vmapping 4 agents instead of 1 rounds differently)."""
    import numpy as np

    from netm_jax.logger import read_metrics

    sweep = _cfg(2, "per").replace(
        seeds=4,
        scenario_sweep=("static", "dynamic"),
        replay=ReplayConfig(name="per", capacity=100, alpha_per_sweep=(0.3, 0.9)),
    )
    summary = host_loop.train(sweep, str(tmp_path / "sweep"), progress=False)
    labels = [(g["scenario"], g["alpha_per"], g["seeds"]) for g in summary["groups"]]
    assert labels == [
        ("static", 0.3, [0, 1]),
        ("static", 0.9, [1, 2]),
        ("dynamic", 0.3, [2, 3]),
        ("dynamic", 0.9, [3, 4]),
    ]
    m = read_metrics(tmp_path / "sweep")
    assert np.allclose(m["per_alpha"][:, -1], [0.3, 0.9, 0.3, 0.9])
    for i, scenario, alpha in ((0, "static", 0.3), (3, "dynamic", 0.9)):
        own = _cfg(2, "per").replace(seeds=1, replay=ReplayConfig(name="per", capacity=100, alpha_per=alpha))
        own = own.replace(env=own.env.replace(scenario=scenario))
        host_loop.train(own, str(tmp_path / f"{scenario}{alpha}"), progress=False)
        o = read_metrics(tmp_path / f"{scenario}{alpha}")
        for k in ("reward", "accuracy", "critic_loss", "per_max_priority"):
            assert np.allclose(m[k][i], o[k][0], rtol=1e-4, atol=1e-6), (scenario, alpha, k, m[k][i], o[k][0])
    with pytest.raises(ConfigError, match="seeds=6 must be a multiple of the 4 groups"):
        sweep.replace(seeds=6)
    with pytest.raises(ConfigError, match="replay.alpha_per_sweep is for per"):
        ReplayConfig(name="ntm", alpha_per_sweep=(0.5,))
    with pytest.raises(
        ConfigError, match="gail.demos='d.npz' holds one scenario's demonstrations; with scenario_sweep leave it empty"
    ):
        TrainConfig(
            replay=ReplayConfig(name="netm", capacity=100),
            gail=GailConfig(demos="d.npz", prefill=16),
            scenario_sweep=("static", "dynamic"),
            seeds=2,
        )
    with pytest.raises(ConfigError, match="scenario_sweep\\[1\\]"):
        _cfg(2).replace(scenario_sweep=("static", "dynamc"), seeds=2)


def test_an_archived_run_reads_the_same_and_resumes(tmp_path):
    """A committed run's metrics are gzipped (experiments.merge); reading, plotting and continuing it see the same
    rows."""
    from netm_jax import checkpoint, logger

    host_loop.train(_cfg(2), str(tmp_path / "r"), progress=False)
    r = tmp_path / "r"
    before, rows = logger.read_metrics(r), _rows(r)
    logger.archive_metrics(r)
    assert not (r / "metrics.jsonl").exists() and (r / "metrics.jsonl.gz").is_file()
    gz = (r / "metrics.jsonl.gz").read_bytes()
    after = logger.read_metrics(r)
    assert before.keys() == after.keys()
    for k in before:
        np.testing.assert_array_equal(after[k], before[k])
    (r / "metrics.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))
    logger.archive_metrics(r)
    assert (r / "metrics.jsonl.gz").read_bytes() == gz  # byte-stable: committing it again changes nothing
    checkpoint.truncate_metrics(r, 1)  # a resume from episode 1 goes back to plain JSONL, its rows cut
    assert not (r / "metrics.jsonl.gz").exists() and _rows(r) == rows[:2]
    with pytest.raises(FileNotFoundError, match="no metrics.jsonl or metrics.jsonl.gz"):
        logger.read_metrics(tmp_path)


def test_overwrite_refused_for_room_keeps_the_old_run(tmp_path, monkeypatch):
    """--overwrite checks the disk before it deletes: a refused replacement loses nothing. The old
    run's own bytes count as free (they would be deleted first)."""
    import shutil
    from collections import namedtuple

    host_loop.train(_cfg(2), str(tmp_path / "r"), progress=False)
    before = sorted(str(f.relative_to(tmp_path)) for f in (tmp_path / "r").rglob("*"))
    old_bytes = sum(f.stat().st_size for f in (tmp_path / "r").rglob("*") if f.is_file())
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**9, 10**9 - 1000, 1000))
    with pytest.raises(ConfigError, match=r"--out '.*r' has 0.00 GiB free"):
        host_loop.train(_cfg(2).replace(episodes=4), str(tmp_path / "r"), overwrite=True, progress=False)
    assert sorted(str(f.relative_to(tmp_path)) for f in (tmp_path / "r").rglob("*")) == before
    # With the old run's bytes (plus the 1000 free) enough for the new one's checkpoints, the replacement goes ahead.
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**9, 10**9 - 1000, 1000 + 10 * old_bytes))
    host_loop.train(_cfg(2).replace(episodes=4), str(tmp_path / "r"), overwrite=True, progress=False)
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["episodes"] == 4
