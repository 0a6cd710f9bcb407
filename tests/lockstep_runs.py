"""Run by tests/test_lockstep.py in a fresh process, its programs compiled at LLVM's optimisation level 1
(the suite's, ``netm_jax.xla_flags.FAST_COMPILE_FLAGS``; forced here whatever the suite's flags say): the
three runs through the host loop, cut after one episode and resumed, then runs B and C each in a program of
their own. Pickles what the tests read to OUT_DIR/result.pkl.

    python tests/lockstep_runs.py OUT_DIR

Why level 1: at level 0, XLA's CPU backend computes a NaN actor gradient from finite inputs inside this
lockstep program on a 2-core AMD EPYC (run C's seed 0 in its third episode). The same inputs in a program of
their own give a finite gradient at level 0, and the whole program is finite at levels 1 and 2 and on a
2-core Xeon at 0: a code-generation fault of level 0 there, not of the training (netm_jax/xla_flags.py).
"""

import contextlib
import io
import os
import pathlib
import pickle
import sys

# The suite's level (conftest.py's flags, inherited) replaced; apply_cpu_flags keeps a level already set.
# A CPU device count is dropped too: the fixture's programs expect one device (two failed: "Expected
# args ... to have 2 shards"). One can be inherited from netm_jax/cli's main, which a test calls in-process
# (conftest.py gives each test its XLA_FLAGS back), or from the user's own environment.
LEVEL, DEVICES = "--xla_backend_optimization_level", "--xla_force_host_platform_device_count"
_flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if not f.startswith((LEVEL + "=", DEVICES + "="))]
os.environ["XLA_FLAGS"] = " ".join(_flags + [f"{LEVEL}=1"])
os.environ["JAX_PLATFORMS"] = "cpu"

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags(fast_compile=True)  # as conftest.py, at level 1

import jax
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from test_lockstep import A, B, C

from netm_jax import lockstep_grid, logger, sharding
from netm_jax.train import initial_state, make_episodes


def main(out: str):
    cache = os.environ.get("NETM_JAX_TEST_CACHE") or pathlib.Path(__file__).resolve().parents[1] / ".jax_cache"
    jax.config.update("jax_compilation_cache_dir", str(cache))  # conftest.py's
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    tmp = pathlib.Path(out)
    cfgs = [c.replace(chunk_episodes=1, checkpoint_every=1) for c in (A, B, C)]
    outs = [str(tmp / "a"), str(tmp / "b"), str(tmp / "c")]
    first = lockstep_grid.train_lockstep(cfgs, outs, [False] * 3, progress=False, stop_after=1)
    (tmp / "a" / "summary.json").unlink()  # as the grid sees a cut run: no summary
    log = io.StringIO()
    with contextlib.redirect_stderr(
        log
    ):  # the resumed call prints its progress: its setup and first-chunk lines are checked
        # Its program compiles in a sibling process (netm_jax/precompile.py) while it restores the runs.
        last = lockstep_grid.train_lockstep([None] * 3, outs, [True] * 3, progress=True, precompile=True)
    alone = []
    for cfg in (B, C):
        _, run = make_episodes(cfg)
        alone.append(jax.tree.map(np.asarray, sharding.jit_chunk(run)(initial_state(cfg), cfg.episodes)[1]))
    result = ((first, last, log.getvalue()), [logger.read_metrics(o) for o in outs], alone)
    with open(tmp / "result.pkl", "wb") as f:
        pickle.dump(result, f)


if __name__ == "__main__":
    main(sys.argv[1])
