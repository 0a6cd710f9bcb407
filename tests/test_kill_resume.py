"""SIGKILL at random moments (some inside checkpoint writes): the run resumes every time and ends
with the same metrics and agents as an uninterrupted run. NETM_KILLS sets how many kills (CI: 6,
for its time budget; docs/reliability.md reports a run of 20)."""

import json
import os
import pathlib
import random
import signal
import subprocess
import sys
import time

import pytest

from netm_jax import config_io, envs
from netm_jax.agents.config import AgentConfig
from netm_jax.replay import ReplayConfig
from netm_jax.train_config import TrainConfig

ROOT = pathlib.Path(__file__).resolve().parents[1]
KILLS = int(os.environ.get("NETM_KILLS", "6"))


def _config_file(tmp_path) -> pathlib.Path:
    env = envs.make_config("static", "osr", "cpu", dynamics="kinematic", episode_length=5, success_window=2)
    # A replay of 20,000 transitions per seed makes each checkpoint about 10 MB, so that a good
    # share of the random kills land while one is being written.
    cfg = TrainConfig(
        env=env,
        agent=AgentConfig(hidden=(16,)),
        replay=ReplayConfig(name="ntm", capacity=20_000),
        episodes=12,
        seeds=2,
        batch_size=8,
        warmup_steps=6,
        chunk_episodes=1,
        checkpoint_every=1,
        keep_checkpoints=2,
    )
    path = tmp_path / "config.json"
    path.write_text(json.dumps(config_io.to_dict(cfg)))
    return path


def _env():
    env = dict(os.environ)  # the suite's fast compiles (conftest.py) too: resume is bitwise at any level
    env.update(
        JAX_PLATFORMS="cpu",
        JAX_COMPILATION_CACHE_DIR=str(ROOT / ".jax_cache"),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.5",
    )
    return env


def _train_cmd(config, out, resume):
    cmd = [sys.executable, "-m", "netm_jax.cli", "train", "--out", str(out), "--quiet"]
    return cmd + (["--resume"] if resume else ["--config", str(config)])


def _rows(d):
    return [json.loads(line) for line in (pathlib.Path(d) / "metrics.jsonl").read_text().splitlines()]


def _writing_checkpoint(run):
    ckpt = run / "checkpoints"
    return ckpt.is_dir() and any("tmp" in p.name for p in ckpt.iterdir())


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_sigkill_at_random_moments_then_resume_equals_an_uninterrupted_run(tmp_path):
    config = _config_file(tmp_path)
    straight = tmp_path / "straight"
    subprocess.run(_train_cmd(config, straight, False), check=True, env=_env(), capture_output=True, timeout=600)
    # A second uninterrupted run, with the compile cache now warm, times what each kill samples.
    t0 = time.perf_counter()
    subprocess.run(
        _train_cmd(config, tmp_path / "timed", False), check=True, env=_env(), capture_output=True, timeout=600
    )
    full = time.perf_counter() - t0

    rng = random.Random(0)
    kills, inside_writes, finished = 0, 0, []
    run = tmp_path / "killed-0"
    while kills < KILLS:
        resume = (run / "config.json").is_file()
        proc = subprocess.Popen(
            _train_cmd(config, run, resume), env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        time.sleep(rng.uniform(0.2, full))
        if proc.poll() is not None:  # this one finished before its kill: check it, start another run
            assert proc.returncode == 0, proc.stderr.read().decode()
            finished.append(run)
            run = tmp_path / f"killed-{len(finished)}"
            continue
        inside_writes += _writing_checkpoint(run)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        kills += 1
    # Whatever state the last kill left, --resume finishes that run too.
    subprocess.run(
        _train_cmd(config, run, (run / "config.json").is_file()),
        check=True,
        env=_env(),
        capture_output=True,
        timeout=600,
    )
    finished.append(run)
    print(
        f"{kills} kills over {len(finished)} runs ({full:.1f} s each uninterrupted), {inside_writes} while a "
        "checkpoint was being written"
    )
    for r in finished:
        assert _rows(r) == _rows(straight), r.name
        assert (r / "agent.msgpack").read_bytes() == (straight / "agent.msgpack").read_bytes(), r.name
