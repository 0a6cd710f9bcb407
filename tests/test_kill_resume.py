"""Process-level faults through the CLI: SIGKILL, SIGINT and SIGTERM at random moments (some inside checkpoint
writes), a second process on the folder, and a filesystem that fills mid-run. Every run ends with the same
metrics and agents as an uninterrupted one. NETM_KILLS sets the SIGKILLs (20 by default; docs/reliability.md)."""

import collections
import json
import os
import pathlib
import random
import shutil
import signal
import subprocess
import sys
import time

import pytest

from netm_jax import checkpoint, config_io, envs
from netm_jax.agents.config import AgentConfig
from netm_jax.replay import ReplayConfig
from netm_jax.train_config import TrainConfig

ROOT = pathlib.Path(__file__).resolve().parents[1]
KILLS = int(os.environ.get("NETM_KILLS", "20"))
GRACEFUL = (signal.SIGINT, signal.SIGTERM)  # after every fifth kill, one of these in turn

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


def _config_file(tmp_path) -> pathlib.Path:
    env = envs.make_config("static", "osr", "cpu", dynamics="kinematic", episode_length=5, success_window=2)
    # Networks of 512 x 512 make the state about 25 MB (the replay allocates only the 20 transitions a seed
    # the run stores), so that a good share of the random kills land while a checkpoint is being written.
    cfg = TrainConfig(
        env=env,
        agent=AgentConfig(hidden=(512, 512)),
        replay=ReplayConfig(name="ntm"),
        episodes=4,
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
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",  # every program: a process's start-up is mostly cache reads
    )
    return env


def _train_cmd(config, out, resume):
    cmd = [sys.executable, "-m", "netm_jax", "train", "--out", str(out), "--quiet"]
    return cmd + (["--resume"] if resume else ["--config", str(config), "--overwrite"])


def _start(config, out, resume):
    return subprocess.Popen(
        _train_cmd(config, out, resume), env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )


def _run(config, out, resume):
    return subprocess.run(_train_cmd(config, out, resume), env=_env(), capture_output=True, text=True, timeout=600)


def _rows(d):
    return [json.loads(line) for line in (pathlib.Path(d) / "metrics.jsonl").read_text().splitlines()]


def _same_run(r, straight):
    assert _rows(r) == _rows(straight), r.name
    assert (r / "agent.msgpack").read_bytes() == (straight / "agent.msgpack").read_bytes(), r.name


def _writing_checkpoint(run):
    ckpt = run / "checkpoints"
    return ckpt.is_dir() and any("tmp" in p.name for p in ckpt.iterdir())


def _wait_for(predicate, timeout=120.0):
    t0 = time.perf_counter()
    while not predicate():
        assert time.perf_counter() - t0 < timeout, "timed out"
        time.sleep(0.05)


def _resumable(run: pathlib.Path) -> bool:
    """Whether --resume continues ``run``: a config and a checkpoint, or a config and no metrics yet. A folder
    with metrics but no checkpoint (a kill before the first one finished) is refused by --resume
    (tests/test_run_safety.py); the documented next command trains it again, with --overwrite."""
    if not (run / "config.json").is_file():
        return False
    return bool(checkpoint.steps(run)) or not (run / "metrics.jsonl").is_file()


def _finish(config, run):
    """Whatever state a fault left, the documented next command finishes the run: --resume, or, where the
    folder holds metrics but no checkpoint (a kill before the first one finished), the run trained again."""
    out = _run(config, run, _resumable(run))
    assert out.returncode == 0, out.stderr[-3000:]


def _holds_lock(run: pathlib.Path, pid: int) -> bool:
    try:
        return json.loads((run / ".lock").read_text())["pid"] == pid
    except (OSError, ValueError, KeyError):
        return False


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The config and an uninterrupted run of it."""
    tmp = tmp_path_factory.mktemp("faults")
    config = _config_file(tmp)
    straight = tmp / "straight"
    out = _run(config, straight, False)
    assert out.returncode == 0, out.stderr[-3000:]
    return config, straight


def _faults() -> list:
    """KILLS SIGKILLs, with SIGINT and SIGTERM in turn after every fifth."""
    faults = []
    for i in range(KILLS):
        faults.append(signal.SIGKILL)
        if i % 5 == 4:
            faults.append(GRACEFUL[(i // 5) % len(GRACEFUL)])
    return faults


def _wait_for_moment(proc, run, rng, graceful: bool) -> str:
    """Sleep until a random moment of ``proc``'s life; returns which kind. A kill: a quarter uniform over its
    first 4 s (imports, compile-cache reads, the folder's opening), half within 1.5 s of its opening the
    folder (its lock taken: training, metrics, checkpoints), a quarter within 50 ms of a checkpoint write's
    start. SIGINT and SIGTERM: within 0.5 s of the folder's opening, so that they meet a run under way (one
    that comes as the process exits is reported by the shell as the signal's, -n here)."""
    u = rng.uniform(0.25, 0.5) if graceful else rng.random()
    if u < 0.25:
        time.sleep(rng.uniform(0.2, 4.0))
        return "start-up"
    _wait_for(lambda: proc.poll() is not None or _holds_lock(run, proc.pid))
    if u < 0.75:
        time.sleep(rng.uniform(0.0, 0.5 if graceful else 1.5))
        return "run"
    _wait_for(lambda: proc.poll() is not None or _writing_checkpoint(run), timeout=300)
    time.sleep(rng.uniform(0.0, 0.05))
    return "write"


def test_kills_and_signals_at_random_moments_then_resume_equals_an_uninterrupted_run(runs, tmp_path):
    """Each fault at a random moment (_wait_for_moment). SIGINT and SIGTERM must exit with 130 or 143 (as a
    shell reports the signal) and leave a folder that --resume continues."""
    config, straight = runs
    faults, rng = _faults(), random.Random(0)
    inside_writes, graceful, finished, moments = 0, [], [], []
    run = tmp_path / "run-0"
    while faults:
        sig = faults[0]
        proc = _start(config, run, _resumable(run))
        moments.append(_wait_for_moment(proc, run, rng, graceful=sig != signal.SIGKILL))
        if proc.poll() is not None:  # done before the fault: check it, start another run
            assert proc.returncode == 0, proc.stderr.read()[-3000:]
            finished.append(run)
            run = tmp_path / f"run-{len(finished)}"
            continue
        faults.pop(0)
        if sig == signal.SIGKILL:
            inside_writes += _writing_checkpoint(run)
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            continue
        proc.send_signal(sig)
        err = proc.communicate(timeout=300)[1]
        graceful.append((sig.name, proc.returncode))
        # 128 + n from the CLI; -n where the signal came before Python had set up its handlers (killed by it);
        # 0 where it came during the last writes of a run that had done all its episodes.
        assert proc.returncode in (0, 128 + sig, -sig), (sig.name, proc.returncode, err[-3000:])
        if proc.returncode == 128 + sig:  # it says how to go on
            assert f"--resume --out {run}" in err or "the same command starts it" in err, err[-2000:]
        if proc.returncode == 0:  # a resumed run with little left can finish first: the signal goes to the next
            faults.insert(0, sig)
            finished.append(run)
            run = tmp_path / f"run-{len(finished)}"
    _finish(config, run)
    finished.append(run)
    print(
        f"{KILLS} kills over {len(finished)} runs, {inside_writes} while a checkpoint was being written; "
        f"moments {dict(collections.Counter(moments))}; signals and exit codes: {graceful}"
    )
    assert inside_writes > 0, "no kill landed inside a checkpoint write: the test lost its point"
    # At least one of each signal came after the folder opened, where a run must stop with its own status.
    assert ("SIGINT", 130) in graceful and ("SIGTERM", 143) in graceful, graceful
    for r in finished:
        _same_run(r, straight)


def test_a_second_train_on_the_folder_is_refused_naming_the_first(runs, tmp_path):
    """The first process stopped (SIGSTOP) once it holds the lock: the second one, with --overwrite, is
    refused before it deletes anything; the first then finishes its run undisturbed."""
    config, straight = runs
    run = tmp_path / "run"
    first = _start(config, run, False)
    try:
        _wait_for(lambda: (run / "config.json").is_file() and _holds_lock(run, first.pid))
        first.send_signal(signal.SIGSTOP)
        second = _run(config, run, False)
        assert second.returncode == 2, second.stderr[-2000:]
        assert f"is in use by another netm-jax process (pid {first.pid} on " in second.stderr
    finally:
        first.send_signal(signal.SIGCONT)
    assert first.wait(timeout=300) == 0, first.stderr.read()[-2000:]
    _same_run(run, straight)


def _mount_tmpfs(where: pathlib.Path, size: str) -> bool:
    where.mkdir()
    if shutil.which("mount") is None:
        return False
    return (
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], capture_output=True
        ).returncode
        == 0
    )


def test_a_filesystem_that_fills_mid_run_stops_it_and_resume_finishes_it(runs, tmp_path):
    """A 100 MB tmpfs passes the check before the run (room for three copies of its 20 MB state), so the run
    starts; once its first checkpoint is on it, a ballast file takes the rest. The run stops with one line and
    exit 1, its last complete checkpoint kept; with the ballast gone, --resume finishes it as if nothing
    happened. Needs the right to mount (root in a container that allows it); tests/test_run_safety.py injects
    the same errors without it."""
    config, straight = runs
    disk = tmp_path / "disk"
    if not _mount_tmpfs(disk, "100m"):
        pytest.skip("mounting a tmpfs is not permitted here")
    try:
        run = disk / "run"
        proc = _start(config, run, False)
        # A step is complete once its file list is beside it (checkpoint.save writes it last).
        _wait_for(lambda: proc.poll() is not None or any((run / "checkpoints").glob(f"[0-9]*/{checkpoint.FILES}")))
        with open(disk / "ballast", "wb") as f:
            try:
                while True:
                    f.write(b"\0" * 2**20)
                    f.flush()
            except OSError:
                pass
        err = proc.communicate(timeout=300)[1]
        lines = err.strip().splitlines()
        assert proc.returncode == 1, err[-3000:]
        assert lines[-1].startswith(f"netm-jax train: stopped: the disk under {run} filled up while writing"), lines[-1]
        assert "is kept: free some space, then `netm-jax train --resume --out" in lines[-1]
        (disk / "ballast").unlink()
        out = _run(config, run, True)
        assert out.returncode == 0, out.stderr[-3000:]
        _same_run(run, straight)
    finally:
        subprocess.run(["umount", str(disk)], check=False)
