"""The ``netm-jax`` command line.

    netm-jax expert --scenario dynamic --episodes 5 --backend cpu   # scripted expert, metrics

Errors in flags or values print one line and exit with status 2, like argparse's own.
"""

from __future__ import annotations

import argparse
import json
import os
import sys


def _cpu_flags():
    # MJX on CPU needs this before jax is imported (DESIGN.md, "A trap on CPU").
    if "--xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").strip()


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def _env_flags(p: argparse.ArgumentParser):
    from netm_jax.envs.config import BACKENDS, DYNAMICS, OBSTACLE_OBS, SCENARIOS
    from netm_jax.rewards import REWARDS

    p.add_argument("--scenario", choices=SCENARIOS, default="static")
    p.add_argument("--reward", choices=REWARDS, default="osr")
    p.add_argument("--backend", choices=BACKENDS, default="cpu")
    p.add_argument("--dynamics", choices=DYNAMICS, default="physics")
    p.add_argument("--obstacle-obs", choices=OBSTACLE_OBS, default="all")


def cmd_expert(args) -> int:
    import jax
    import numpy as np

    from netm_jax import envs, expert

    env = envs.make(args.scenario, args.reward, args.backend, dynamics=args.dynamics, obstacle_obs=args.obstacle_obs)
    policy = jax.jit(expert.make_policy(env.cfg))
    key = jax.random.PRNGKey(args.seed)
    if args.backend == "mjx":
        from netm_jax.envs.rollout import rollout

        final, _ = jax.jit(lambda k: rollout(env, policy, k, args.episodes))(key)
        per_episode = {k: np.asarray(final[k]) for k in ("accuracy", "safe_rate", "episode_reward", "success")}
    else:
        rows = []
        for k in jax.random.split(key, args.episodes):
            s = env.reset(k)
            for _ in range(env.cfg.episode_length):
                s = env.step(s, np.asarray(policy(s.obs), np.float64))
            rows.append({m: float(s.metrics[m]) for m in ("accuracy", "safe_rate", "episode_reward", "success")})
        per_episode = {m: np.array([r[m] for r in rows]) for m in rows[0]}
    summary = {k: {"mean": float(v.mean()), "std": float(v.std())} for k, v in per_episode.items()}
    print(
        f"scripted expert, {args.scenario} scenario, {args.episodes} episodes ({args.backend}, {args.dynamics}): "
        f"accuracy {100 * summary['accuracy']['mean']:.1f}%  safe rate {100 * summary['safe_rate']['mean']:.1f}%  "
        f"success {100 * summary['success']['mean']:.0f}%  reward {summary['episode_reward']['mean']:.0f}"
    )
    if args.json:
        print(json.dumps(summary))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="netm-jax", description="Expert-guided replay for obstacle-avoiding Panda trajectories.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("expert", help="run the scripted expert and print its metrics")
    _env_flags(p)
    p.add_argument("--episodes", type=_positive_int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="also print the summary as JSON")
    p.set_defaults(func=cmd_expert)
    return parser


def main(argv: list[str] | None = None) -> int:
    _cpu_flags()
    parser = build_parser()
    args = parser.parse_args(argv)
    from netm_jax.validation import ConfigError

    try:
        return args.func(args)
    except ConfigError as err:
        print(f"netm-jax {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
