"""One process per run folder: ``RUN_DIR/.lock``, held with ``flock`` and naming its holder.

    lock = RunLock(run_dir, out="runs/sac")   # refuses when another live process holds it
    ...
    lock.release()

The kernel drops a ``flock`` when its process dies, however it dies (SIGKILL included), so a lock file
left behind by a killed run holds no lock: the next process takes it over and says whose it was. A lock
held by a live process refuses with that process's pid, host and start time.
"""

from __future__ import annotations

import datetime
import fcntl
import json
import os
import pathlib
import socket
import sys

from netm_jax.validation import ConfigError

LOCK_FILE = ".lock"


def _holder(fd: int) -> dict:
    try:
        return json.loads(os.pread(fd, 4096, 0).decode() or "{}")
    except (ValueError, UnicodeDecodeError):  # a holder killed while writing it: no name to give
        return {}


def _describe(holder: dict) -> str:
    if not holder:
        return "a process that left no name"
    return f"pid {holder.get('pid')} on {holder.get('host')}, since {holder.get('since')}"


class RunLock:
    """Held from construction to :meth:`release` (or the process's end)."""

    def __init__(self, run_dir: pathlib.Path, out: str | None = None):
        self.path = pathlib.Path(run_dir) / LOCK_FILE
        out = out or str(run_dir)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _holder(fd)
                os.close(fd)
                raise ConfigError(
                    f"--out {out!r} is in use by another netm-jax process ({_describe(holder)}); wait for it to "
                    "end or stop it (nothing was changed)"
                ) from None
            try:  # a holder that released (and unlinked) the file between our open and flock: try again
                if os.fstat(fd).st_ino == os.stat(self.path).st_ino:
                    break
            except FileNotFoundError:
                pass
            os.close(fd)
        stale = _holder(fd)
        if stale:
            print(f"{out}: taking over the lock of {_describe(stale)}, which is gone", file=sys.stderr)
        me = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "since": datetime.datetime.now().isoformat(timespec="seconds"),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(me).encode(), 0)
        os.fsync(fd)
        self.fd = fd

    def release(self) -> None:
        if self.fd is None:
            return
        self.path.unlink(missing_ok=True)  # before the unlock: a process waiting on this file then retries
        os.close(self.fd)
        self.fd = None
