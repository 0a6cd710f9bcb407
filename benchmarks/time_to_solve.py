"""Time to solve: wall-clock until the dynamic scenario is solved as well as the paper's best, in the fast
``num_envs`` regime (many environments per agent).

    python benchmarks/time_to_solve.py                                   # GPU: both rewards, 256 envs x 1 update
    python benchmarks/time_to_solve.py --settings 4x1 --episodes 4 --chunk 2 --seeds 1 --capacity 2000   # CPU smoke

"Solved": the last-100-episode mean accuracy (mean over seeds) reaches the paper's best, 62.69 %
(NETM-SAC, environment 2, Table 2), and the safe rate 99.5 %. With ``num_envs`` environments an
agent's logged episode is the mean of its ``num_envs`` parallel episodes, so 100 of them hold
100 x num_envs episodes. Each reward (``--rewards``: the paper's OSR, and ours, OSR plus GSR's arrival
bonus, written as GSR with its other terms off) and each setting ``ENVSxUPDATES`` (environments per
agent x gradient updates per environment step) trains SAC from scratch in chunks of ``--chunk``
episodes through the same jitted loop as ``netm-jax train`` (``make_chunk``), until solved,
``--episodes`` or ``--budget-s`` of wall-clock (compile included). Writes
``benchmarks/results/time_to_solve/<card>.{md,json}``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

import jax
import numpy as np
from common import Results, add_results_arg

from netm_jax import config_io, envs, rewards, sharding
from netm_jax.agents import sac
from netm_jax.agents.config import AgentConfig
from netm_jax.replay import ReplayConfig
from netm_jax.train import make_chunk, seed_keys
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError

PAPER_BEST = 0.6269  # NETM-SAC, environment 2 (dynamic), Table 2
SAFE = 0.995
# The rewards compared: the paper's OSR, and OSR plus GSR's arrival bonus R2 at delta = 8 (docs/environment.md,
# reward.c2_local), as GSR with its velocity term, global repulsion and progress bonus off.
REWARDS = {
    "osr": ("osr", {}),
    "osr+r2": ("gsr", {"c2": 0.0, "c3": 0.0, "tau": 0.0, "c2_local": 15.0, "delta": 8.0}),
}


def parse_setting(text: str):
    try:
        envs_, updates = (int(x) for x in text.lower().split("x"))
        assert envs_ >= 1 and updates >= 1
    except (ValueError, AssertionError):
        raise argparse.ArgumentTypeError(
            f"--settings: {text!r} is not ENVSxUPDATES with both >= 1 (e.g. 256x4)"
        ) from None
    return envs_, updates


def env_config(reward: str, dynamics: str = "kinematic"):
    """The dynamic scenario's env config with one of :data:`REWARDS`."""
    name, constants = REWARDS[reward]
    cfg = envs.make_config("dynamic", name, "mjx", dynamics=dynamics)
    return dataclasses.replace(cfg, reward=rewards.replace_constants(cfg.reward, constants, f"reward {reward!r}"))


def train_config(reward: str, num_envs: int, updates: int, args) -> TrainConfig:
    """The run's config: this script's flags, then ``--set``'s fields over them (validated as a run's are)."""
    cfg = TrainConfig(
        env=env_config(reward, args.dynamics),
        agent=AgentConfig(algo="sac"),
        replay=ReplayConfig(capacity=args.capacity),
        seeds=args.seeds,
        seed=args.seed,
        num_envs=num_envs,
        updates_per_step=updates,
        episodes=args.episodes,
        warmup_steps=args.warmup_steps,
        chunk_episodes=args.chunk,
    )
    if not args.set:
        return cfg
    try:
        return config_io.from_dict(config_io.apply_sets(config_io.to_dict(cfg), args.set))
    except TypeError as err:  # a value of the wrong type reaching a dataclass's own checks
        raise ConfigError(f"--set: {err}") from None


def solve(cfg: TrainConfig, budget_s: float) -> dict:
    """Train ``cfg`` chunk by chunk until solved, ``cfg.episodes`` or ``budget_s``."""
    init, run = make_chunk(cfg)
    chunk = sharding.jit_chunk(run)
    t0 = time.perf_counter()
    ts = jax.jit(jax.vmap(init))(seed_keys(cfg))
    acc, safe, first_call, done, solved_at, solved_episodes, best = [], [], None, 0, None, None, 0.0
    trace = {k: [] for k in ("episodes", "s", "accuracy", "safe_rate")}  # the last-100 figures after each chunk
    while done < cfg.episodes and time.perf_counter() - t0 < budget_s:
        n = min(cfg.chunk_episodes, cfg.episodes - done)
        c0 = time.perf_counter()
        ts, m = chunk(ts, n)
        acc.append(np.asarray(m["accuracy"]))  # (seeds, n): the sync point
        safe.append(np.asarray(m["safe_rate"]))
        first_call = time.perf_counter() - c0 if first_call is None else first_call
        done += n
        a, s = np.concatenate(acc, 1)[:, -100:].mean(), np.concatenate(safe, 1)[:, -100:].mean()
        if done >= min(100, cfg.episodes):
            best = max(best, float(a))
        for k, v in (
            ("episodes", done),
            ("s", round(time.perf_counter() - t0, 2)),
            ("accuracy", round(float(a), 4)),
            ("safe_rate", round(float(s), 5)),
        ):
            trace[k].append(v)
        if done >= min(100, cfg.episodes) and a >= PAPER_BEST and s >= SAFE:
            solved_at, solved_episodes = time.perf_counter() - t0, done
            break
    a_all, s_all = np.concatenate(acc, 1), np.concatenate(safe, 1)
    return {
        "num_envs": cfg.num_envs,
        "updates_per_step": cfg.updates_per_step,
        "seeds": cfg.seeds,
        "solved": solved_at is not None,
        "solved_s_incl_compile": solved_at,
        "wall_s": time.perf_counter() - t0,
        "first_call_s_incl_compile": first_call,
        "solved_at_episode": solved_episodes,
        "episodes": done,
        "env_steps_per_agent": done * cfg.num_envs * cfg.env.episode_length,
        "last100_accuracy": float(a_all[:, -100:].mean()),
        "last100_safe_rate": float(s_all[:, -100:].mean()),
        "best_last100_accuracy": best,
        "trace": trace,
    }


def table(rows: list) -> str:
    lines = [
        "| reward | envs per agent | updates per step | solved | time (compile incl.) | first call | episodes | "
        "last-100 accuracy | safe rate |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        t = f"{r['solved_s_incl_compile']:.0f} s" if r["solved"] else f"not in {r['wall_s']:.0f} s"
        lines.append(
            f"| {r['reward']} | {r['num_envs']} | {r['updates_per_step']} | {'yes' if r['solved'] else 'no'} | {t} | "
            f"{r['first_call_s_incl_compile']:.0f} s | {r['episodes']} | {100 * r['last100_accuracy']:.2f} % | "
            f"{100 * r['last100_safe_rate']:.2f} % |"
        )
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rewards", nargs="+", choices=list(REWARDS), default=list(REWARDS))
    p.add_argument("--settings", type=parse_setting, nargs="+", default=[parse_setting("256x1")])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--seed", type=int, default=0, help="the first agent's seed (agent i gets seed + i)")
    p.add_argument("--episodes", type=int, default=2000, help="most episodes per agent before giving up")
    p.add_argument("--budget-s", type=float, default=120.0, help="most wall-clock per run, compile included")
    p.add_argument("--chunk", type=int, default=10, help="episodes per jitted call (the check runs between calls)")
    p.add_argument("--capacity", type=int, default=1_000_000)
    p.add_argument("--warmup-steps", type=int, default=1000)
    p.add_argument("--dynamics", choices=("kinematic", "physics"), default="kinematic")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="any config field over the flags' (netm-jax train's --set), e.g. env.fk=kernel",
    )
    add_results_arg(p)
    args = p.parse_args(argv)
    # Every run's config first (and SAC's target entropy, whose range needs the action size): a bad --set stops here.
    try:
        runs = [(r, train_config(r, e, u, args)) for r in args.rewards for e, u in args.settings]
        for _, cfg in runs:
            sac.target_entropy(cfg.agent, cfg.env.action_size)
    except ConfigError as err:
        raise SystemExit(f"time_to_solve: {err}") from None
    out = Results("time_to_solve", args.results)
    settings = {"target_accuracy": PAPER_BEST, "target_safe_rate": SAFE, "budget_s": args.budget_s, "seeds": args.seeds}
    rows = []
    for reward, cfg in runs:
        rows.append({"reward": reward, **solve(cfg, args.budget_s)})
        out.save({**settings, "rows": rows})
    out.write_md(
        f"Dynamic scenario, SAC, {args.seeds} seeds, {args.dynamics} dynamics; solved: last-100 accuracy >= "
        f"{100 * PAPER_BEST:.2f} % at a safe rate >= {100 * SAFE:.1f} %. Rewards: `osr` the paper's, `osr+r2` "
        f"OSR plus GSR's arrival bonus (delta = 8).\n\n" + table(rows)
    )


if __name__ == "__main__":
    main()
