"""Run-to-run determinism of the jitted training loop on whatever device jax finds.

    python -m experiments.determinism --out $OUT/determinism.json

Builds one training chunk (SAC, uniform replay, static scenario, kinematic dynamics, 3 seeds
vmapped), runs it twice from the same initial state with the same compiled program, and reports
the largest absolute difference in every per-episode metric and in the agents' parameters. On
CPU the two are bitwise equal (the tests hold them to it); this measures what the GPU gives.
"""

from __future__ import annotations

import argparse
import json
import pathlib

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

import jax
import jax.numpy as jnp
import numpy as np

from netm_jax import envs
from netm_jax.agents.config import AgentConfig
from netm_jax.replay import ReplayConfig
from netm_jax.train import make_chunk, seed_keys
from netm_jax.train_config import TrainConfig


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--replay", default="uniform")
    p.add_argument("--out", default="determinism.json")
    args = p.parse_args(argv)
    cfg = TrainConfig(
        env=envs.make_config("static", "osr", "mjx", dynamics="kinematic"),
        agent=AgentConfig(algo="sac"),
        replay=ReplayConfig(name=args.replay, capacity=100_000),
        seeds=3,
        episodes=args.episodes,
    )
    init, run = make_chunk(cfg)
    ts0 = jax.jit(jax.vmap(init))(seed_keys(cfg), jnp.arange(cfg.seeds))
    chunk = jax.jit(jax.vmap(run, in_axes=(0, None)), static_argnums=1)
    a_ts, a_m = chunk(ts0, args.episodes)
    b_ts, b_m = chunk(ts0, args.episodes)

    def diff(x, y):
        return float(np.max(np.abs(np.asarray(x, np.float64) - np.asarray(y, np.float64))))

    metrics = {k: diff(a_m[k], b_m[k]) for k in a_m}
    params = max(diff(x, y) for x, y in zip(jax.tree.leaves(a_ts.agent), jax.tree.leaves(b_ts.agent)))
    device = jax.devices()[0]
    result = {
        "device": getattr(device, "device_kind", device.platform),
        "jax": jax.__version__,
        "episodes": args.episodes,
        "replay": args.replay,
        "bitwise_equal": all(v == 0.0 for v in metrics.values()) and params == 0.0,
        "max_abs_diff_metrics": metrics,
        "max_abs_diff_agent_params": params,
        "accuracy_last_episode": np.asarray(a_m["accuracy"])[:, -1].tolist(),
    }
    pathlib.Path(args.out).write_text(json.dumps(result, indent=2))
    print(json.dumps({k: v for k, v in result.items() if k != "max_abs_diff_metrics"}, indent=2))
    print({k: v for k, v in metrics.items() if v})


if __name__ == "__main__":
    main()
