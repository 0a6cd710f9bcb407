"""Device memory of the training state, per agent, for every method: issue 7's "48 agents with 1e6
transitions each must fit one 80 GB card".

    python benchmarks/memory.py --out benchmarks/results/memory.json

Exact bytes of everything a run keeps on the device between steps (agent networks and optimiser
states, target networks, the replay structures at their full capacity, NETM's generator,
discriminator and their buffers, keys, counters), from ``jax.eval_shape`` of the learner's
``init``: nothing is allocated, so it runs anywhere. Not included: XLA's temporaries inside a
step (batches, activations; megabytes at batch 64) and, for NETM, the demonstrations (constants
of the program, about 100 episodes x 100 steps x 33 floats = 1.3 MB).
"""

from __future__ import annotations

import argparse
import json

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402  (before jax starts)

apply_cpu_flags()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from netm_jax import demos, envs, gail_pipeline  # noqa: E402
from netm_jax.agents.config import AgentConfig  # noqa: E402
from netm_jax.replay import ReplayConfig  # noqa: E402
from netm_jax.train import make_learner  # noqa: E402
from netm_jax.train_config import TrainConfig  # noqa: E402

GIB = 2**30


def state_bytes(cfg: TrainConfig) -> int:
    pipeline = None
    if cfg.replay.name == "netm":
        env = envs.from_config(cfg.env)
        n, t, o, a = 100, cfg.env.episode_length, cfg.env.observation_size, cfg.env.action_size
        fake = demos.Demos(np.zeros((n, t, o), np.float32), np.zeros((n, t, a), np.float32), np.zeros((n, t), np.float32),
                           np.zeros((n, t, o), np.float32), {}, n, 0)  # fmt: skip  (shapes are all that matter here)
        pipeline = gail_pipeline.make(cfg.gail, cfg.agent, env, fake, cfg.batch_size)
    learner = make_learner(cfg, cfg.env.observation_size, pipeline)
    shapes = jax.eval_shape(learner.init, jax.random.PRNGKey(0), 0)
    return int(sum(np.prod(x.shape) * x.dtype.itemsize for x in jax.tree.leaves(shapes)))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--capacity", type=int, default=1_000_000)
    p.add_argument("--agents", type=int, default=48)
    p.add_argument("--card-gib", type=float, default=80.0)
    p.add_argument("--out", default="memory.json")
    args = p.parse_args(argv)
    env = envs.make_config("dynamic", "osr", "mjx", dynamics="kinematic")
    rows = []
    for algo in ("ddpg", "sac"):
        for replay in ("uniform", "per", "ntm", "netm"):
            cfg = TrainConfig(env=env, agent=AgentConfig(algo=algo), replay=ReplayConfig(name=replay, capacity=args.capacity),
                              seeds=1, memory_limit_bytes=1 << 50)  # fmt: skip
            b = state_bytes(cfg)
            rows.append({"algo": algo, "replay": replay, "bytes_per_agent": b, "gib_agents": b * args.agents / GIB,
                         "fits": b * args.agents / GIB <= args.card_gib})  # fmt: skip
    result = {"capacity": args.capacity, "agents": args.agents, "card_gib": args.card_gib, "rows": rows}
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
    print(f"# Training state on the device, replay capacity {args.capacity:,} per pool\n")
    print(f"| method | per agent | {args.agents} agents | fits {args.card_gib:.0f} GiB |\n|---|---|---|---|")
    for r in rows:
        name = {"uniform": "", "per": "PER-", "ntm": "NTM-", "netm": "NETM-"}[r["replay"]] + r["algo"].upper()
        print(f"| {name} | {r['bytes_per_agent'] / 2**20:,.0f} MiB | {r['gib_agents']:.1f} GiB | {'yes' if r['fits'] else 'no'} |")


if __name__ == "__main__":
    main()
