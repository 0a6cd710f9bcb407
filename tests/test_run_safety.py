"""A run folder never loses a run: resume refusals, damaged checkpoints, symlinks, the lock, a full disk,
atomic writes, and the numerical guard's four flags. In-process, on one small run trained once and copied;
the faults that belong to a process (signals, kills, a second process, a real full filesystem) are in
tests/test_kill_resume.py."""

import errno
import json
import os
import pathlib
import shutil
import struct
import subprocess
import sys

import numpy as np
import pytest

from netm_jax import checkpoint, cli, config_io, files, host_loop, logger, run_folder
from netm_jax.run_lock import RunLock
from netm_jax.validation import ConfigError
from test_checkpoint import _cfg, _rows

pytestmark = pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")


def _config(episodes=4):
    return _cfg(episodes, "per").replace(checkpoint_every=2, keep_checkpoints=3)


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """4 episodes straight: checkpoints at episodes 2 and 4."""
    out = tmp_path_factory.mktemp("safety") / "straight"
    host_loop.train(_config(), str(out), progress=False)
    assert checkpoint.steps(out) == [2, 4]
    return out


def _copy(straight, tmp_path, name="r") -> pathlib.Path:
    dst = tmp_path / name
    shutil.copytree(straight, dst)
    return dst


def _listing(d: pathlib.Path) -> dict:
    return {str(f.relative_to(d)): f.read_bytes() for f in sorted(d.rglob("*")) if f.is_file()}


def _same_run(r, straight):
    assert _rows(r) == _rows(straight)
    assert (r / "agent.msgpack").read_bytes() == (straight / "agent.msgpack").read_bytes()


def _resume_cli(r, *extra, capsys=None) -> tuple:
    code = cli.main(["train", "--resume", "--out", str(r), "--quiet", *extra])
    err = capsys.readouterr().err if capsys is not None else ""
    return code, err


# --- --resume never deletes what it cannot train again -------------------------------------------------------


def test_resume_refuses_a_finished_run_without_checkpoints(straight, tmp_path, capsys):
    """The shape of a committed or merged run: metrics archived, final agents, no checkpoints."""
    r = _copy(straight, tmp_path)
    shutil.rmtree(r / "checkpoints")
    logger.archive_metrics(r)
    before = _listing(r)
    code, err = _resume_cli(r, capsys=capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "holds archived metrics, agent.msgpack, summary.json but no checkpoint to continue from" in err
    assert f"--config {r}/config.json --episodes N --out NEW_FOLDER" in err and "--overwrite" in err
    assert _listing(r) == before  # nothing written, nothing shortened


def test_resume_with_only_a_config_starts_the_run_again(straight, tmp_path):
    """A run stopped in its set-up (before any episode) holds nothing a rerun would not write again."""
    r = tmp_path / "r"
    r.mkdir()
    shutil.copy(straight / "config.json", r / "config.json")
    host_loop.train(None, str(r), progress=False, resume=True)
    _same_run(r, straight)


# --- damaged checkpoints: verified, set aside, the newest intact one used ---------------------------------------


def _data_files(step_dir: pathlib.Path) -> list:
    return sorted(
        (f for f in step_dir.rglob("*") if f.is_file() and f.parent.name == "d"), key=lambda f: -f.stat().st_size
    )


def _flip_bits(step_dir):
    f = _data_files(step_dir)[0]
    data = bytearray(f.read_bytes())
    for i in range(len(data) // 4, len(data) // 4 + 3):
        data[i] ^= 0x10
    f.write_bytes(bytes(data))


def _cut_short(step_dir):
    f = _data_files(step_dir)[0]
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])


def _junk_metadata(step_dir):
    (step_dir / "default" / "_METADATA").write_text("{not json")


def _missing_data(step_dir):
    for d in [p for p in step_dir.rglob("d") if p.is_dir()]:
        shutil.rmtree(d)


DAMAGE = {"bit flips": _flip_bits, "cut short": _cut_short, "junk metadata": _junk_metadata, "no data": _missing_data}


@pytest.mark.parametrize("damage", DAMAGE, ids=lambda d: d.replace(" ", "_"))
def test_a_damaged_checkpoint_is_set_aside_and_the_previous_one_used(straight, tmp_path, damage, capsys):
    r = _copy(straight, tmp_path)
    (r / "summary.json").unlink()
    DAMAGE[damage](r / "checkpoints" / "4")
    host_loop.train(None, str(r), progress=False, resume=True)
    err = capsys.readouterr().err
    line = next(x for x in err.splitlines() if x.startswith("checkpoint 4 is damaged"))
    assert line.endswith(f"moved to {r / 'corrupt_checkpoints'}/, using episode 2"), line
    assert (r / "corrupt_checkpoints" / "4").is_dir() and checkpoint.steps(r) == [2, 4]  # 4 written again
    _same_run(r, straight)
    if damage == "bit flips":  # TensorBoard holds each episode once: the resumed call's events replaced the first's
        assert _tensorboard_steps(r) == {tag: [1, 2, 3, 4] for tag in _tensorboard_steps(straight)}


def test_no_intact_checkpoint_is_refused_in_one_line(straight, tmp_path, capsys):
    r = _copy(straight, tmp_path)
    _flip_bits(r / "checkpoints" / "4")
    _junk_metadata(r / "checkpoints" / "2")
    before = _listing(r)
    code, err = _resume_cli(r, capsys=capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "holds no intact checkpoint to resume from (4: its content differs from the digest" in err
    assert "2: default/_METADATA is cut or grown" in err
    assert _listing(r) == before


def test_resume_at_picks_an_older_checkpoint_and_refuses_a_damaged_one(straight, tmp_path, capsys):
    r = _copy(straight, tmp_path)
    code, err = _resume_cli(r, "--resume-at", "2", capsys=capsys)
    assert code == 0, err
    assert "deleted the checkpoints after episode 2 ([4]): the run writes them again" in err
    _same_run(r, straight)
    _cut_short(r / "checkpoints" / "2")
    code, err = _resume_cli(r, "--resume-at", "2", capsys=capsys)
    assert code == 2 and "holds no intact checkpoint to resume from (2: default/" in err, err
    assert "is cut or grown" in err
    code, err = _resume_cli(r, "--resume-at", "3", capsys=capsys)
    assert code == 2 and "holds no checkpoint at episode 3 (it holds [2, 4])" in err, err
    assert cli.main(["train", "--out", str(r), "--resume-at", "2"]) == 2
    assert "--resume-at picks the checkpoint --resume continues from: pass --resume too" in capsys.readouterr().err


def _tensorboard_steps(run_dir) -> dict:
    """tag -> the steps of its scalar events, over every event file (TFRecord framing, tensorboardX's protos)."""
    from tensorboardX.proto import event_pb2

    steps = {}
    for f in sorted((run_dir / "tensorboard").glob("events.*")):
        data, at = f.read_bytes(), 0
        while at < len(data):
            (n,) = struct.unpack("<Q", data[at : at + 8])
            event = event_pb2.Event.FromString(data[at + 12 : at + 12 + n])
            at += 12 + n + 4
            for v in event.summary.value:
                steps.setdefault(v.tag, []).append(event.step)
    return {tag: sorted(s) for tag, s in steps.items()}


# --- files and folders -----------------------------------------------------------------------------------------


def test_overwrite_refuses_a_symlink_and_changes_nothing(straight, tmp_path, capsys):
    r = _copy(straight, tmp_path)
    elsewhere = tmp_path / "scratch"
    shutil.move(r / "checkpoints", elsewhere)
    (r / "checkpoints").symlink_to(elsewhere)
    before, held = _listing(r), _listing(elsewhere)
    argv = ["train", "--config", str(r / "config.json"), "--out", str(r), "--overwrite", "--quiet"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert f"--overwrite: {r}/checkpoints is a symbolic link (to {elsewhere})" in err and "nothing was changed" in err
    assert _listing(r) == before and _listing(elsewhere) == held


def test_a_second_process_on_the_folder_is_refused_and_a_stale_lock_taken_over(straight, tmp_path, capsys):
    r = _copy(straight, tmp_path)
    (r / "summary.json").unlink()
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"from netm_jax.run_lock import RunLock; RunLock({str(r)!r}); print('held', flush=True); "
            "import time; time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(ConfigError, match=rf"is in use by another netm-jax process \(pid {holder.pid} on "):
            host_loop.train(None, str(r), progress=False, resume=True)
    finally:
        holder.kill()
        holder.wait()
    assert not (r / "summary.json").exists()
    # The holder died without releasing it: the lock file names a dead pid, and the next process takes it over.
    host_loop.train(None, str(r), progress=False, resume=True)
    assert f"taking over the lock of pid {holder.pid} on " in capsys.readouterr().err
    assert not (r / ".lock").exists()  # released at the end
    lock = RunLock(r)  # and a lock held in this process refuses another open of the same folder
    with pytest.raises(ConfigError, match="in use by another netm-jax process"):
        RunLock(r)
    lock.release()


def test_write_atomic_leaves_the_old_file_when_a_write_fails(tmp_path, monkeypatch):
    path = tmp_path / "summary.json"
    files.write_atomic(path, "old")

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="No space left"):
        files.write_atomic(path, "new " * 1000)
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_the_run_folder_code_writes_no_file_in_place():
    """Every write of a run folder's files goes through files.write_atomic; the metrics log appends."""
    root = pathlib.Path(run_folder.__file__).parent
    rooms = ["run_folder.py", "run_folder_checks.py", "checkpoint.py", "logger.py", "host_loop.py", "gail/rounds.py"]
    for name in rooms:
        text = (root / name).read_text()
        for pattern in (".write_text(", ".write_bytes(", 'open("w")', "open('w')"):
            assert pattern not in text, f"{name} writes with {pattern} in place"


# --- a full disk during the run ----------------------------------------------------------------------------------

TENSORSTORE_ENOSPC = (
    'RESOURCE_EXHAUSTED: Error writing "a/0" in OCDBT database: Failed to write 480897 bytes to file 14: '
    "No space left on device [os_error_code='28']"
)


@pytest.mark.parametrize("where", ["checkpoint", "metrics"])
def test_a_disk_that_fills_mid_run_stops_it_with_its_last_checkpoint(straight, tmp_path, monkeypatch, capsys, where):
    """The disk fills at episode 4: orbax's TensorStore error (its text, as measured on a full tmpfs) or
    Python's ENOSPC from the metrics log. One line, exit 1, checkpoint 2 kept; --resume then finishes it."""
    r = tmp_path / "r"
    if where == "checkpoint":
        real = checkpoint.save

        def save(mngr, episode, state):
            if episode == 4:
                raise ValueError(TENSORSTORE_ENOSPC)
            real(mngr, episode, state)

        monkeypatch.setattr(checkpoint, "save", save)
    else:
        real = logger.RunLogger.write

        def write(self, first, metrics):
            if first == 2:
                self._file.write('{"episode": 3, "se')  # part of a row written, then the disk is full
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            real(self, first, metrics)

        monkeypatch.setattr(logger.RunLogger, "write", write)
    cfg = _config().replace(chunk_episodes=2)
    cfg_file = tmp_path / "config.yaml"
    cfg_file.write_text(json.dumps(config_io.to_dict(cfg)))
    code = cli.main(["train", "--config", str(cfg_file), "--out", str(r), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and err[-1].startswith(f"netm-jax train: stopped: the disk under {r} filled up while writing"), err
    assert err[-1].endswith(
        f"(episode 2) is kept: free some space, then `netm-jax train --resume --out {r}` continues from it"
    )
    assert checkpoint.steps(r) == [2] and not list((r / "checkpoints").glob("*tmp*"))
    monkeypatch.undo()
    assert cli.main(["train", "--resume", "--out", str(r), "--quiet"]) == 0
    _same_run(r, straight)


# --- the numerical guard's four flags ----------------------------------------------------------------------------


@pytest.mark.parametrize("quantity", ["obs", "loss", "params"])
def test_nan_in_observations_losses_and_parameters_is_caught(tmp_path, quantity):
    """Rewards: test_checkpoint.py. Each poisons seed 1 from episode 2; the guard names that quantity."""
    cfg = _config(3).replace(debug_nan_seed=1, debug_nan_episode=2, debug_nan_in=quantity, checkpoint_every=1)
    with pytest.raises(
        run_folder.NonFiniteError,
        match=f"non-finite {quantity} in seed 1 at episode 2; last good checkpoint: episode 1",
    ):
        host_loop.train(cfg, str(tmp_path / "r"), progress=False)
    diag = json.loads((tmp_path / "r" / "diagnostic.json").read_text())
    assert (diag["seed"], diag["episode"], diag["quantity"]) == (1, 2, quantity)
    assert checkpoint.steps(tmp_path / "r") == [1]
    seed0 = [row for row in _rows(tmp_path / "r") if row["seed"] == 0]
    assert all(np.isfinite(v) for row in seed0 for v in row.values())
    with pytest.raises(ConfigError, match="debug_nan_in='grads' is not one of"):
        cfg.replace(debug_nan_in="grads")
