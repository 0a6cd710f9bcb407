"""Run by tests/test_lockstep.py in a fresh process, its programs compiled at LLVM's optimisation level 1
(the suite's too since session 48, ``netm_jax.xla_flags.FAST_COMPILE_FLAGS``; forced here whatever the
suite's flags say): the three runs through the host
loop, cut after one episode and resumed, then runs B and C each in a program of their own. Pickles
what the tests read to OUT_DIR/result.pkl.

    python tests/lockstep_runs.py OUT_DIR

Why level 1: at level 0, XLA's CPU backend computed a NaN actor gradient from finite inputs inside
this lockstep program on a 2-core AMD EPYC (run C's seed 0 in its third episode; session 34,
benchmarks/NOTES.md). The same inputs in a program of their own gave a finite gradient at level 0,
and the whole program was finite at levels 1 and 2 and on a 2-core Xeon at 0: a code-generation fault
of level 0 there, not of the training. Level 1 compiled the tests' tiny MJX chunk in 13.5 s against 10.3 s
at 0, and the whole suite at 1 took a fifth longer, so the rest of the suite stayed at 0 until a second
fault of level 0 (session 48, netm_jax/xla_flags.py).
"""

import contextlib
import io
import os
import pathlib
import pickle
import sys

# The suite's level (conftest.py's flags, inherited) replaced; apply_cpu_flags keeps a level already set.
# A CPU device count is dropped too: the fixture's programs expect one device (two failed: "Expected
# args ... to have 2 shards"). Session 34 met one inherited from netm_jax/cli.py's main, which a test
# had called in-process; conftest.py now gives each test its XLA_FLAGS back, but a count the user's
# own environment sets would do the same.
LEVEL, DEVICES = "--xla_backend_optimization_level", "--xla_force_host_platform_device_count"
_flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if not f.startswith((LEVEL + "=", DEVICES + "="))]
os.environ["XLA_FLAGS"] = " ".join(_flags + [f"{LEVEL}=1"])
os.environ["JAX_PLATFORMS"] = "cpu"

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402

apply_cpu_flags(fast_compile=True)  # as conftest.py, at level 1

import jax  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from test_lockstep import A, B, C  # noqa: E402

from netm_jax import logger, runner, sharding  # noqa: E402
from netm_jax.runner import initial_state  # noqa: E402
from netm_jax.train import make_episodes  # noqa: E402


def main(out: str):
    jax.config.update("jax_compilation_cache_dir", str(pathlib.Path(__file__).resolve().parents[1] / ".jax_cache"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    tmp = pathlib.Path(out)
    cfgs = [c.replace(chunk_episodes=1, checkpoint_every=1) for c in (A, B, C)]
    outs = [str(tmp / "a"), str(tmp / "b"), str(tmp / "c")]
    # The first call compiles its program ahead in a thread (netm_jax/compile_ahead.py, off by default), the resumed one not.
    first = runner.train_lockstep(cfgs, outs, [False] * 3, progress=False, stop_after=1, compile_ahead=True)
    (tmp / "a" / "summary.json").unlink()  # as the grid sees a cut run: no summary
    log = io.StringIO()
    with contextlib.redirect_stderr(log):  # the resumed call prints its progress: its setup and first-chunk lines are checked
        # Its program compiles in a sibling process (netm_jax/precompile.py) while it restores the runs.
        last = runner.train_lockstep([None] * 3, outs, [True] * 3, progress=True, precompile=True)
    alone = []
    for cfg in (B, C):
        _, run = make_episodes(cfg)
        alone.append(jax.tree.map(np.asarray, sharding.jit_chunk(run)(initial_state(cfg), cfg.episodes)[1]))
    result = ((first, last, log.getvalue()), [logger.read_metrics(o) for o in outs], alone)
    with open(tmp / "result.pkl", "wb") as f:
        pickle.dump(result, f)


if __name__ == "__main__":
    main(sys.argv[1])
