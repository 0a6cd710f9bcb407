"""Test setup: CPU XLA flags (fast compiles) before jax is imported, a persistent compile cache, shared envs.

MJX on CPU needs --xla_cpu_use_fusion_emitters=false (docs/performance.md, "MJX on a CPU"): without it
the Panda's kinematics takes seconds a call. Compiling an MJX step still takes 10-20 s here, so
compiled environments are built once per session and shared by the tests that need them.
"""

import os
import pathlib

from netm_jax.xla_flags import apply_cpu_flags

# fast_compile: the suite is mostly XLA compiles of tiny programs; a low LLVM optimisation level without its
# expensive passes compiles them several times faster (level 1: level 0 miscompiles, netm_jax/xla_flags.py).
# Subprocesses the tests start inherit the flags.
apply_cpu_flags(fast_compile=True)
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Rendering tests draw headless through OSMesa (Debian's libosmesa6, which .ci/run installs; without it they skip);
# MuJoCo reads this once, when it is imported.
from netm_jax.gl_backend import choose_gl  # noqa: E402

choose_gl()
# The commands' own compile cache (netm_jax/compile_cache.py) stays off in the processes the tests start,
# so the suite writes nothing under the user's home; this process uses _CACHE below.
os.environ.setdefault("NETM_JAX_COMPILE_CACHE", "off")

import jax
import pytest

# NETM_JAX_TEST_CACHE moves it out of the checkout: .ci/run keeps it across clean clones of the repository,
# so that CI compiles only the programs a change touched (a cold cache costs the suite about 8 more minutes).
_CACHE = pathlib.Path(
    os.environ.get("NETM_JAX_TEST_CACHE") or pathlib.Path(__file__).resolve().parents[1] / ".jax_cache"
)
jax.config.update("jax_compilation_cache_dir", str(_CACHE))
# Every program, however quick its compile: the suite's tiny programs repeat across files and processes.
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

from netm_jax import envs


# The files that take longest, heaviest first (seconds of a cold run on a 2-core CPU: 265, 250, 190, 160, 150,
# 130, 105, 105, 70, 70, 65, 50). `--dist loadfile` hands the files to the two workers in collection order, so
# starting these first lets both workers finish together (longest-first) instead of one running a long file
# alone at the end.
HEAVIEST_FIRST = (
    "test_kill_resume.py",
    "test_notebooks.py",
    "test_checkpoint.py",
    "test_lockstep.py",
    "test_train.py",
    "test_gail.py",
    "test_env_mjx.py",
    "test_run_safety.py",
    "test_compile_cache.py",
    "test_replay_cap.py",
    "test_ik_kernel.py",
    "test_gail_schedule.py",
    "test_sharding.py",
)


def pytest_collection_modifyitems(config, items):
    """Heaviest files first (HEAVIEST_FIRST), then the rest in their order; a file's own tests keep theirs."""
    rank = {name: i for i, name in enumerate(HEAVIEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.fixture(autouse=True)
def _restore_xla_flags():
    """Give each test back the XLA_FLAGS it started with. netm_jax.cli.main adds a CPU device count to
    os.environ when a test calls it in-process (too late for this process's jax, which has started), and
    without this every later subprocess in that pytest worker would inherit it (a lockstep run in one then
    fails "Expected args ... to have 2 shards")."""
    before = os.environ.get("XLA_FLAGS")
    yield
    if before is None:
        os.environ.pop("XLA_FLAGS", None)
    else:
        os.environ["XLA_FLAGS"] = before


@pytest.fixture(scope="session")
def cpu_env_factory():
    cache = {}

    def get(scenario="dynamic", reward="gsr", **kw):
        key = (scenario, reward, tuple(sorted(kw.items())))
        if key not in cache:
            cache[key] = envs.make(scenario, reward, "cpu", **kw)
        return cache[key]

    return get


@pytest.fixture(scope="session")
def mjx_dynamic():
    """The MJX env (dynamic scenario, GSR, physics) with jitted reset and step, compiled once."""
    env = envs.make("dynamic", "gsr", "mjx")
    return env, jax.jit(env.reset), jax.jit(env.step)
