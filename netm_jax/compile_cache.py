"""JAX's persistent compilation cache for the ``netm-jax`` commands: on by default.

A run's first call is mostly XLA compiling the training program. On an H200 that is 53-59 s of
the 67 s time to solve. On a 2-core CPU the quickstart took 25.6-26.5 s without the cache and
18.1-19.8 s with it warm; on an H200 the physics grid's training program compiled in 11.0 s from a
warm cache against 128.4 s cold (docs/performance.md).
With the cache on, a later run with the same shapes (another seed, the same command again, a
resumed run) reads its programs from disk. A program read back is the one compiled before, so
the results are the same.

Where the cache is, first match wins:

1. JAX's own setting: ``JAX_COMPILATION_CACHE_DIR``, or ``jax.config``'s
   ``jax_compilation_cache_dir`` set before the command runs (the test suite sets it).
2. ``NETM_JAX_COMPILE_CACHE``: a folder, or ``off`` (or empty) for no cache.
3. ``$XDG_CACHE_HOME/netm-jax/jax``, else ``~/.cache/netm-jax/jax``.

JAX keeps only programs that took at least ``jax_persistent_cache_min_compile_time_secs`` to
compile: 1 s by default in JAX, 0 here (every program) unless
``JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS`` is set. The CPU backend's env step is a few dozen
programs that each compile in under a second, and at JAX's 1 s the quickstart kept 2 of its 35.
The folder is not pruned (the quickstart's: 0.9 MB): delete it to free the space. JAX writes an
entry in place, so a run killed while writing one leaves it cut short. Later runs read such an
entry as a miss with JAX's warning ("Error reading persistent compilation cache entry") and
compile that program again, with the same results (tests/test_compile_cache.py); deleting the
folder stops the warning.

The ``experiments`` and ``benchmarks`` scripts leave the cache off unless JAX's setting turns it
on: they report wall-clock with the compile included, and a warm cache would hide it.
"""

from __future__ import annotations

import os
import pathlib
import sys
from typing import Mapping, Optional

from netm_jax.validation import ConfigError

ENV = "NETM_JAX_COMPILE_CACHE"
MIN_COMPILE_S = 0.0  # every program is kept (JAX's default: those that took 1 s or more)
_OFF = ("", "off")


def default_dir(environ: Mapping[str, str]) -> pathlib.Path:
    """``$XDG_CACHE_HOME/netm-jax/jax``, else ``~/.cache/netm-jax/jax``."""
    base = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "netm-jax" / "jax"


def chosen_dir(environ: Mapping[str, str]) -> tuple[Optional[pathlib.Path], bool]:
    """(the folder, whether ``NETM_JAX_COMPILE_CACHE`` named it); (None, True) where it says off."""
    if ENV in environ:
        value = environ[ENV].strip()
        return (None, True) if value.lower() in _OFF else (pathlib.Path(value).expanduser(), True)
    return default_dir(environ), False


def _usable(path: pathlib.Path) -> Optional[str]:
    """None where ``path`` is a folder this process can write (made if missing), else why not."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        return f"cannot make the folder: {err.strerror or err}"
    if not os.access(path, os.W_OK | os.X_OK):
        return "the folder is not writable"
    return None


def enable(environ: Mapping[str, str] = os.environ) -> Optional[str]:
    """Turn the cache on unless JAX's setting already chose a folder or ``NETM_JAX_COMPILE_CACHE``
    says off; returns the folder in use, or None.

    Call it before the first compile. A folder named in ``NETM_JAX_COMPILE_CACHE`` that cannot be
    used raises a ``ConfigError`` naming the variable. If the default folder cannot be used, the
    command prints a warning and runs without a cache: nobody asked for that folder."""
    import jax

    current = jax.config.jax_compilation_cache_dir
    if current:
        return current
    path, named = chosen_dir(environ)
    if path is None:
        return None
    why = _usable(path)
    if why is not None:
        if named:
            raise ConfigError(
                f"{ENV}={environ[ENV]!r}: {why} (name a writable folder, or {ENV}=off for no compile cache)"
            )
        print(
            f"netm-jax: warning: no compile cache, {path}: {why} (set {ENV} to a writable folder, or {ENV}=off)",
            file=sys.stderr,
        )
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    return str(path)
