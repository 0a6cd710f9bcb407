"""The scripted expert's accuracy and safe rate over N episodes of each scenario (MJX rollout).

    python -m experiments.expert_baseline --episodes 100 --out experiments/results/expert_baseline

Writes ``expert_baseline.md`` and ``expert_baseline.json`` under ``--out``; quoted in
docs/environment.md. Episodes are vmapped, steps scanned, on whatever device jax finds.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

import jax
import numpy as np

from netm_jax import envs, expert
from netm_jax.envs.rollout import rollout


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--dynamics", nargs="+", default=["physics", "kinematic"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="experiments/results/expert_baseline")
    args = p.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    device = jax.devices()[0]
    rows = []
    for scenario in ("static", "dynamic"):
        for dyn in args.dynamics:
            env = envs.make(scenario, "osr", "mjx", dynamics=dyn)
            policy = expert.make_policy(env.cfg)
            t0 = time.perf_counter()
            final, traj = jax.jit(lambda k: rollout(env, policy, k, args.episodes))(jax.random.PRNGKey(args.seed))
            jax.block_until_ready(final)
            wall = time.perf_counter() - t0
            collided = np.asarray(traj["collision"]).any(axis=1)
            rows.append(
                {
                    "scenario": scenario,
                    "dynamics": dyn,
                    "episodes": args.episodes,
                    "accuracy_mean": float(np.mean(final["accuracy"])),
                    "accuracy_std": float(np.std(final["accuracy"])),
                    "safe_rate_mean": float(np.mean(final["safe_rate"])),
                    "safe_rate_std": float(np.std(final["safe_rate"])),
                    "success_rate": float(np.mean(final["success"])),
                    "episodes_with_collision": int(collided.sum()),
                    "episode_reward_mean": float(np.mean(final["episode_reward"])),
                    "wall_s_incl_compile": wall,
                }
            )
    cmd = f"python -m experiments.expert_baseline --episodes {args.episodes} --seed {args.seed}"
    lines = [
        f"# Scripted expert, {args.episodes} episodes per scenario (OSR reward)",
        "",
        f"Made by `{cmd}` on {getattr(device, 'device_kind', device.platform)} ({device.platform}).",
        "",
        "| scenario | dynamics | accuracy | safe rate | success | episodes with a collision | episode reward (OSR) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scenario']} | {r['dynamics']} | {100 * r['accuracy_mean']:.1f}% ± {100 * r['accuracy_std']:.1f} | "
            f"{100 * r['safe_rate_mean']:.1f}% ± {100 * r['safe_rate_std']:.1f} | {100 * r['success_rate']:.0f}% | "
            f"{r['episodes_with_collision']} / {r['episodes']} | {r['episode_reward_mean']:.0f} |"
        )
    (out / "expert_baseline.md").write_text("\n".join(lines) + "\n")
    (out / "expert_baseline.json").write_text(
        json.dumps({"device": getattr(device, "device_kind", device.platform), "command": cmd, "rows": rows}, indent=2)
    )
    print("\n".join(lines))


if __name__ == "__main__":
    main()
