"""Writing a run folder's files so that a kill or a full disk never leaves one half-written.

Every file of a run folder but the append-only ``metrics.jsonl`` is written whole or not at all
(:func:`write_atomic`): into a temporary file beside it, flushed and fsynced, renamed over the old one, and
the folder fsynced so that the rename itself survives a power cut. ``metrics.jsonl`` takes one write per
chunk; a last line cut short by a kill is dropped when the run resumes (``checkpoint.truncate_metrics``).
"""

from __future__ import annotations

import errno
import os
import pathlib

DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)


class DiskFullError(RuntimeError):
    """The disk under a run folder filled up during the run; the last complete checkpoint is kept."""


def fsync_folder(folder: pathlib.Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: pathlib.Path, data: str | bytes) -> None:
    """Write ``path`` whole or not at all: a process killed (or a disk filled) mid-write leaves the old file
    intact and no temporary file behind."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb" if isinstance(data, bytes) else "w") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_folder(path.parent)


def is_disk_full(err: BaseException) -> bool:
    """Whether ``err`` (or an error it was raised from) is a full disk or quota: Python's ``OSError`` with
    ENOSPC or EDQUOT, or TensorStore's error for the same under orbax, a ``ValueError`` whose text carries
    the OS error."""
    while err is not None:
        if isinstance(err, OSError) and err.errno in DISK_FULL_ERRNOS:
            return True
        text = str(err)
        if any(f"os_error_code='{code}'" in text for code in DISK_FULL_ERRNOS) or any(
            os.strerror(code) in text for code in DISK_FULL_ERRNOS
        ):
            return True
        err = err.__cause__ or err.__context__
    return False
