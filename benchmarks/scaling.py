"""Scaling over devices: the same many-agent training program on 1, 2, 4, ... local devices.

    python benchmarks/scaling.py --out $OUT/scaling.json                        # every count the host has
    XLA_FLAGS=--xla_force_host_platform_device_count=4 python benchmarks/scaling.py \\
        --seeds 4 --episodes 1 --devices 1 2 4 --episode-length 10 --out /tmp/scaling.json   # CPU smoke

``--seeds`` agents (default 48: the Table 2 grid's 8 methods x 2 scenarios x 3 seeds, here all
SAC with uniform replay, dynamic scenario, OSR, the paper's protocol: one env per agent, one
update per step) run as one program split over the devices with ``netm_jax.sharding`` (the code
path of ``netm-jax train --devices N``). For each count: compile + first call, then the steady
time of ``--episodes`` episodes, env steps/s, and the scaling efficiency t_1 / (n t_n) against the
one-device run of the same call. Prints a Markdown table and writes JSON after every row.
"""

from __future__ import annotations

import argparse
import json
import pathlib

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402  (before jax starts)

apply_cpu_flags()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from netm_jax import envs, sharding  # noqa: E402
from netm_jax.agents.config import AgentConfig  # noqa: E402
from netm_jax.replay import ReplayConfig  # noqa: E402
from netm_jax.runner import seed_keys  # noqa: E402
from netm_jax.train import make_chunk  # noqa: E402
from netm_jax.train_config import TrainConfig  # noqa: E402
from timing import first_and_steady  # noqa: E402  (benchmarks/timing.py)


def measure(cfg: TrainConfig, devices: int, episodes: int) -> dict:
    mesh = sharding.seed_mesh(cfg.seeds, devices)
    init, run = make_chunk(cfg)
    ts = jax.jit(sharding.vmap_seeds(init, mesh))(seed_keys(cfg), jnp.arange(cfg.seeds))
    _, first, steady = first_and_steady(sharding.jit_chunk(run, mesh), ts, episodes)
    steps = cfg.seeds * episodes * cfg.env.episode_length
    return {"devices": devices, "compile_and_first_s": first, "steady_s": steady, "env_steps_per_s": steps / steady}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=48)
    p.add_argument("--episodes", type=int, default=5, help="episodes per timed call")
    p.add_argument("--episode-length", type=int, default=100)
    p.add_argument("--devices", type=int, nargs="*", help="device counts (default: 1, 2, 4, ... up to all)")
    p.add_argument("--dynamics", default="kinematic")
    p.add_argument("--out", default="scaling.json")
    args = p.parse_args(argv)
    n_all = len(jax.devices())
    counts = args.devices or [c for c in (1, 2, 4, 8, 16) if c <= n_all]
    cfg = TrainConfig(env=envs.make_config("dynamic", "osr", "mjx", dynamics=args.dynamics, episode_length=args.episode_length),
                      agent=AgentConfig(algo="sac"), replay=ReplayConfig(capacity=100_000), seeds=args.seeds,
                      episodes=args.episodes, warmup_steps=0)  # fmt: skip
    device = jax.devices()[0]
    result = {"device": getattr(device, "device_kind", device.platform), "devices_available": n_all, "jax": jax.__version__,
              "seeds": args.seeds, "episodes_timed": args.episodes, "episode_length": args.episode_length, "rows": []}  # fmt: skip
    lines = ["| devices | agents per device | compile + first call | steady | env steps/s | efficiency t1/(n tn) |", "|---|---|---|---|---|---|"]
    for n in counts:
        row = measure(cfg, n, args.episodes)
        result["rows"].append(row)
        base = next((r["steady_s"] for r in result["rows"] if r["devices"] == 1), None)  # the 1-device run, if made
        row["efficiency"] = None if base is None else base / (n * row["steady_s"])
        pathlib.Path(args.out).write_text(json.dumps(result, indent=2))
        eff = "-" if row["efficiency"] is None else f"{row['efficiency']:.2f}"
        lines.append(f"| {n} | {args.seeds // n} | {row['compile_and_first_s']:.1f} s | {row['steady_s']:.2f} s | {row['env_steps_per_s']:,.0f} | {eff} |")
    print(f"# Scaling over devices ({result['device']}, {args.seeds} agents, {args.episodes} episodes timed)\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
