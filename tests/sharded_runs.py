"""Run by tests/test_sharding.py in a fresh process with 4 forced CPU devices (the XLA flag has to be
set before jax starts): the same tiny run on 1 device and, with the mjx backend, on 4; with the cpu
backend, one run on 4 devices stopped halfway and resumed on 2. Prints one JSON line: for each run, its
metrics and the path of its final agent.

    python tests/sharded_runs.py OUT_DIR {cpu,cpu-jit,mjx}     # cpu-jit: the cpu backend with cpu_loop="jit"
"""

import json
import os
import pathlib
import sys

os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
if sys.argv[2:3] == ["cpu-jit"]:
    # LLVM's level 1 whatever the suite's (apply_cpu_flags keeps a level already set): at 0 on a 2-core EPYC the
    # jitted loop's 2- and 4-device runs go NaN in episode 2, finite at levels 1 and 2 (XLA's level-0 fault,
    # netm_jax/xla_flags.py).
    os.environ["XLA_FLAGS"] += " --xla_backend_optimization_level=1"
os.environ["JAX_PLATFORMS"] = "cpu"

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags(fast_compile=True)  # as conftest.py

import jax

from netm_jax import envs, host_loop
from netm_jax.agents.config import AgentConfig
from netm_jax.logger import read_metrics
from netm_jax.replay import ReplayConfig
from netm_jax.train_config import TrainConfig


def main(out: str, backend: str):
    loop = (
        "jit" if backend == "cpu-jit" else "host"
    )  # cpu-jit: the cpu backend's jitted loop (its callback on each device)
    backend = "cpu" if backend == "cpu-jit" else backend
    cache = os.environ.get("NETM_JAX_TEST_CACHE") or os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "..", ".jax_cache"
    )
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    assert len(jax.devices()) == 4, jax.devices()
    env = envs.make_config("static", "osr", backend, dynamics="kinematic", episode_length=6, success_window=2)
    cfg = TrainConfig(
        env=env,
        agent=AgentConfig(algo="sac", hidden=(16,)),
        replay=ReplayConfig(capacity=200),
        episodes=4,
        seeds=4,
        batch_size=8,
        warmup_steps=8,
        chunk_episodes=2,
        checkpoint_every=2,
        cpu_loop=loop,
    )
    result = {}

    def record(name, run_dir, summary):
        m = read_metrics(run_dir)
        result[name] = {
            "devices": summary["devices"],
            "agent": str(pathlib.Path(run_dir, "agent.msgpack")),
            "metrics": {k: v.tolist() for k, v in m.items()},
        }

    for n in (1,) if backend == "cpu" else (1, 4):  # cpu: the 4-device run is the first half of the resumed one
        d = f"{out}/{backend}-{loop}-{n}"
        record(f"devices={n}", d, host_loop.train(cfg, d, progress=False, devices=n))
    if backend == "cpu":  # the cheap backend to compile: a checkpoint of 4 devices restored onto 2
        d = f"{out}/{backend}-{loop}-resumed"
        host_loop.train(cfg, d, progress=False, devices=4, stop_after=2)
        record("4 then resumed on 2", d, host_loop.train(None, d, progress=False, resume=True, devices=2))
    print(json.dumps(result))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "mjx")
