"""Device memory of the training state, per agent, for every method: does the ten-seed Table 2 grid
(240 agents, replay.capacity 1e6, 1000 episodes) fit one 80 GB card?

    python benchmarks/memory.py          # benchmarks/results/memory/eval_shape.{md,json}

Exact bytes of everything a run keeps on the device between steps (agent networks and optimiser
states, target networks, the replay structures as allocated (what the run stores, at most the
capacity; ``TrainConfig.replay_allocated``) and at their full capacity, NETM's generator,
discriminator and their buffers, keys, counters), from ``jax.eval_shape`` of the learner's
``init``: nothing is allocated, so it runs anywhere. Not included: XLA's temporaries inside a
step (batches, activations; megabytes at batch 64). NETM's demonstrations are counted at 100 episodes.
"""

from __future__ import annotations

import argparse

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

import jax
import numpy as np

from common import Results, add_results_arg

from netm_jax import envs
from netm_jax.agents.config import AgentConfig
from netm_jax.gail import demos
from netm_jax.gail import pipeline as gail_pipeline
from netm_jax.learner import make_learner
from netm_jax.replay import ReplayConfig
from netm_jax.train_config import TrainConfig

GIB = 2**30


def state_bytes(cfg: TrainConfig) -> int:
    pipeline = None
    if cfg.replay.name == "netm":
        env = envs.from_config(cfg.env)
        n, t, o, a = 100, cfg.env.episode_length, cfg.env.observation_size, cfg.env.action_size
        fake = demos.Demos(
            np.zeros((n, t, o), np.float32),
            np.zeros((n, t, a), np.float32),
            np.zeros((n, t), np.float32),
            np.zeros((n, t, o), np.float32),
            {},
            n,
            0,
        )  # shapes are all that matter here
        pipeline = gail_pipeline.make(cfg.gail, cfg.agent, env, fake, cfg.batch_size)
    learner = make_learner(cfg, cfg.env.observation_size, pipeline)
    shapes = jax.eval_shape(learner.init, jax.random.PRNGKey(0), 0)
    return int(sum(np.prod(x.shape) * x.dtype.itemsize for x in jax.tree.leaves(shapes)))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--capacity", type=int, default=1_000_000, help="replay.capacity, the paper's 1e6")
    p.add_argument("--episodes", type=int, default=1000, help="the run's length: what its buffers store")
    p.add_argument("--seeds", type=int, default=10, help="seeds a cell of the Table 2 grid")
    p.add_argument("--card-gib", type=float, default=80.0)
    add_results_arg(p)
    args = p.parse_args(argv)
    env = envs.make_config("dynamic", "osr", "mjx", dynamics="kinematic")
    rows = []
    for algo in ("ddpg", "sac"):
        for replay in ("uniform", "per", "ntm", "netm"):
            cfg = TrainConfig(
                env=env,
                agent=AgentConfig(algo=algo),
                replay=ReplayConfig(name=replay, capacity=args.capacity),
                episodes=args.episodes,
                seeds=1,
                memory_limit_bytes=1 << 50,
            )
            # The whole configured capacity: a run long enough to fill it.
            full = cfg.replace(episodes=-(-args.capacity // (cfg.env.episode_length * cfg.num_envs)))
            # The grid's agents of this method: two scenarios, PER's three alphas.
            agents = args.seeds * 2 * (3 if replay == "per" else 1)
            b = state_bytes(cfg)
            rows.append(
                {
                    "algo": algo,
                    "replay": replay,
                    "bytes_per_agent": b,
                    "bytes_per_agent_full": state_bytes(full),
                    "grid_agents": agents,
                    "grid_bytes": b * agents,
                }
            )
    grid = sum(r["grid_bytes"] for r in rows) / GIB
    agents = sum(r["grid_agents"] for r in rows)
    # Exact bytes from eval_shape: the same on any machine, so one file.
    out = Results("memory", args.results, name="eval_shape")
    out.save({**vars(args), "results": None, "rows": rows, "grid_gib": grid, "grid_agents": agents})
    stored = args.episodes * env.episode_length
    lines = [
        f"Training state on the device (exact, from `jax.eval_shape`): replay.capacity {args.capacity:,} a pool, "
        f"allocated as a {args.episodes}-episode run stores it ({min(stored, args.capacity):,} transitions a pool, "
        "`TrainConfig.replay_allocated`), and at the full capacity.",
        "",
        f"| method | per agent | at the full {args.capacity:,} | agents in the grid | their state |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        name = {"uniform": "", "per": "PER-", "ntm": "NTM-", "netm": "NETM-"}[r["replay"]] + r["algo"].upper()
        lines.append(
            f"| {name} | {r['bytes_per_agent'] / 2**20:,.0f} MiB | {r['bytes_per_agent_full'] / 2**20:,.0f} MiB | "
            f"{r['grid_agents']} | {r['grid_bytes'] / GIB:.1f} GiB |"
        )
    fits = "fits" if grid <= args.card_gib else "does not fit"
    grid_line = f"The Table 2 grid at {args.seeds} seeds a cell: {agents} agents, {grid:.1f} GiB"
    lines += ["", f"{grid_line}: {fits} {args.card_gib:.0f} GiB."]
    out.write_md("\n".join(lines))


if __name__ == "__main__":
    main()
