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
    # LLVM's level 1, not the suite's 0 (apply_cpu_flags keeps a level already set): at 0 on a 2-core EPYC the
    # jitted loop's 2- and 4-device runs went NaN in episode 2, finite at levels 1 and 2; the mjx loop's
    # 1-device run of the same config went NaN at 0 too (XLA's level-0 fault, benchmarks/NOTES.md sessions 34-35, 45).
    os.environ["XLA_FLAGS"] += " --xla_backend_optimization_level=1"
os.environ["JAX_PLATFORMS"] = "cpu"

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402

apply_cpu_flags(fast_compile=True)  # as conftest.py

import jax  # noqa: E402

from netm_jax import envs, runner  # noqa: E402
from netm_jax.agents.config import AgentConfig  # noqa: E402
from netm_jax.logger import read_metrics  # noqa: E402
from netm_jax.replay import ReplayConfig  # noqa: E402
from netm_jax.train_config import TrainConfig  # noqa: E402


def main(out: str, backend: str):
    loop = "jit" if backend == "cpu-jit" else "host"  # cpu-jit: the cpu backend's jitted loop (its callback on each device)
    backend = "cpu" if backend == "cpu-jit" else backend
    cache = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".jax_cache")
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    assert len(jax.devices()) == 4, jax.devices()
    env = envs.make_config("static", "osr", backend, dynamics="kinematic", episode_length=6, success_window=2)
    cfg = TrainConfig(env=env, agent=AgentConfig(algo="sac", hidden=(16,)), replay=ReplayConfig(capacity=200),
                      episodes=4, seeds=4, batch_size=8, warmup_steps=8, chunk_episodes=2, checkpoint_every=2, cpu_loop=loop)  # fmt: skip
    result = {}

    def record(name, run_dir, summary):
        m = read_metrics(run_dir)
        result[name] = {"devices": summary["devices"], "agent": str(pathlib.Path(run_dir, "agent.msgpack")),
                        "metrics": {k: v.tolist() for k, v in m.items()}}  # fmt: skip

    for n in (1,) if backend == "cpu" else (1, 4):  # cpu: the 4-device run is the first half of the resumed one
        d = f"{out}/{backend}-{loop}-{n}"
        record(f"devices={n}", d, runner.train(cfg, d, progress=False, devices=n))
    if backend == "cpu":  # the cheap backend to compile: a checkpoint of 4 devices restored onto 2
        d = f"{out}/{backend}-{loop}-resumed"
        runner.train(cfg, d, progress=False, devices=4, stop_after=2)
        record("4 then resumed on 2", d, runner.train(None, d, progress=False, resume=True, devices=2))
    print(json.dumps(result))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "mjx")
