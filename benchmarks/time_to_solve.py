"""Time to solve (issue 7, target 5): wall-clock until the dynamic scenario is solved as well as the
paper's best, in the fast ``num_envs`` regime.

    python benchmarks/time_to_solve.py --out $OUT/time_to_solve.json                       # GPU
    python benchmarks/time_to_solve.py --settings 4x1 --episodes 4 --chunk 2 --seeds 1 \
        --capacity 2000 --budget-s 120                                                    # CPU smoke
    python benchmarks/time_to_solve.py --reward gsr --reward-set c2=0 c3=0 tau=0 c2_local=15   # OSR + arrival bonus
    python benchmarks/time_to_solve.py ... --target-entropy -6        # SAC's temperature aiming lower than -|A|
    python benchmarks/time_to_solve.py ... --no-backup-entropy --keep-going    # no entropy term in the critic's target
    python benchmarks/time_to_solve.py ... --set agent.critic_lr=3e-4          # any config field, as `netm-jax train --set`

"Solved": the last-100-episode mean accuracy (mean over seeds) reaches the paper's best, 62.69 %
(NETM-SAC, environment 2, Table 2), and the safe rate 99.5 %. With ``num_envs`` environments an
agent's logged episode is the mean of its ``num_envs`` parallel episodes, so 100 of them hold
100 x num_envs episodes. Each setting ``ENVSxUPDATES`` (environments per agent x gradient updates
per environment step) trains SAC from scratch in chunks of ``--chunk`` episodes through the same
jitted loop as ``netm-jax train`` (``make_chunk``), until solved, ``--episodes`` or ``--budget-s``
of wall-clock (compile included). Prints a Markdown table and writes JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import time

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402  (before jax starts)

apply_cpu_flags()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from netm_jax import config_io, envs, rewards, sharding  # noqa: E402
from netm_jax.agents import sac  # noqa: E402
from netm_jax.agents.config import AgentConfig  # noqa: E402
from netm_jax.replay import ReplayConfig  # noqa: E402
from netm_jax.runner import seed_keys  # noqa: E402
from netm_jax.train import make_chunk  # noqa: E402
from netm_jax.train_config import TrainConfig  # noqa: E402
from netm_jax.validation import ConfigError  # noqa: E402

PAPER_BEST = 0.6269  # NETM-SAC, environment 2 (dynamic), Table 2
SAFE = 0.995
PROBE = 4096  # latest stored observations an agent's policy statistics are taken at
POLICY_STATS = ("entropy", "entropy_gaussian", "entropy_tanh", "log_std", "saturated")


@jax.jit
def probe_policy(ts, key):
    """sac.policy_stats at each agent's latest PROBE stored observations (uniform replay's ring buffer), means
    over the agents: where the policy's entropy goes while the temperature climbs."""

    def one(agent, buf, k):
        n = jnp.maximum(buf.size, 1)
        idx = (buf.insert - 1 - jnp.arange(PROBE) % n) % buf.data.obs.shape[0]
        return sac.policy_stats(agent, buf.data.obs[idx], k)

    keys = jax.random.split(key, ts.key.shape[0])
    return jax.tree.map(jnp.mean, jax.vmap(one)(ts.agent, ts.replay, keys))


def parse_setting(text: str):
    try:
        envs_, updates = (int(x) for x in text.lower().split("x"))
        assert envs_ >= 1 and updates >= 1
    except (ValueError, AssertionError):
        raise argparse.ArgumentTypeError(f"--settings: {text!r} is not ENVSxUPDATES with both >= 1 (e.g. 256x4)") from None
    return envs_, updates


def parse_reward_set(text: str):
    try:
        return rewards.parse_constant(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"--reward-set: {err}") from None


def env_config(args):
    """The dynamic scenario's env config with ``--reward`` and ``--reward-set``'s constants."""
    cfg = envs.make_config("dynamic", args.reward, "mjx", dynamics=args.dynamics)
    try:
        return dataclasses.replace(cfg, reward=rewards.replace_constants(cfg.reward, dict(args.reward_set), "--reward-set"))
    except ConfigError as err:
        raise SystemExit(f"time_to_solve: {err}") from None


def reward_label(args) -> str:
    return args.reward.upper() + "".join(f", {k} = {v:g}" for k, v in args.reward_set)


def train_config(num_envs: int, updates: int, args) -> TrainConfig:
    """The setting's config: this script's flags, then ``--set``'s fields over them (validated as a run's are)."""
    cfg = TrainConfig(
        env=env_config(args),
        agent=AgentConfig(algo="sac", target_entropy=args.target_entropy, backup_entropy=not args.no_backup_entropy),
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


def solve(cfg: TrainConfig, args) -> dict:
    """Train ``cfg`` (a setting's ``train_config``) chunk by chunk until solved, ``cfg.episodes`` or ``--budget-s``."""
    init, run = make_chunk(cfg)
    chunk = sharding.jit_chunk(run)
    t0 = time.perf_counter()
    ts = jax.jit(jax.vmap(init))(seed_keys(cfg))
    acc, safe, first_call, done, solved_at, solved_episodes = [], [], None, 0, None, None
    best, best_safe = 0.0, 0.0
    # Per chunk: the last-100 figures and the chunk's learning signals (means over seeds and episodes), to
    # see what goes with a fall in accuracy past its peak (benchmarks/results/time_to_solve_r2.md).
    trace = {k: [] for k in ("episodes", "s", "accuracy", "safe_rate", "reward", "critic_loss", "actor_loss", "temperature", *POLICY_STATS)}
    while done < cfg.episodes and time.perf_counter() - t0 < args.budget_s:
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
            best_safe = max(best_safe, float(a)) if s >= SAFE else best_safe
        row = {"episodes": done, "s": round(time.perf_counter() - t0, 2), "accuracy": round(float(a), 4), "safe_rate": round(float(s), 5)}
        row.update({k: float(np.nanmean(np.asarray(m[k]))) for k in ("reward", "critic_loss", "actor_loss", "temperature") if k in m})
        p0 = time.perf_counter()  # the probe is a diagnostic: its time (and its compile) is kept off the clock
        row.update({k: float(v) for k, v in probe_policy(ts, jax.random.fold_in(jax.random.PRNGKey(0), done)).items()})
        t0 += time.perf_counter() - p0
        for k in trace:
            trace[k].append(row.get(k))
        if solved_at is None and done >= min(100, cfg.episodes) and a >= PAPER_BEST and s >= SAFE:
            solved_at = time.perf_counter() - t0
            solved_episodes = done
            if not args.keep_going:
                break
    wall = time.perf_counter() - t0
    a_all, s_all = np.concatenate(acc, 1), np.concatenate(safe, 1)
    return {
        "num_envs": cfg.num_envs, "updates_per_step": cfg.updates_per_step, "seeds": cfg.seeds, "solved": solved_at is not None,
        "solved_s_incl_compile": solved_at, "wall_s": wall, "first_call_s_incl_compile": first_call,
        "solved_at_episode": solved_episodes, "episodes": done, "env_steps_per_agent": done * cfg.num_envs * 100,
        "last100_accuracy": float(a_all[:, -100:].mean()), "last100_safe_rate": float(s_all[:, -100:].mean()),
        "best_last100_accuracy": best, "best_last100_accuracy_while_safe": best_safe,
        "trace": trace,
    }  # fmt: skip


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--settings", type=parse_setting, nargs="+", default=[parse_setting(s) for s in ("64x1", "256x1", "256x4")])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--seed", type=int, default=0, help="the first agent's seed (agent i gets seed + i)")
    p.add_argument("--episodes", type=int, default=2000, help="most episodes per agent before giving up")
    p.add_argument("--budget-s", type=float, default=150.0, help="most wall-clock per setting, compile included")
    p.add_argument("--chunk", type=int, default=10, help="episodes per jitted call (the check runs between calls)")
    p.add_argument("--capacity", type=int, default=1_000_000)
    p.add_argument("--warmup-steps", type=int, default=1000)
    p.add_argument("--reward", choices=("osr", "gsr"), default="osr")
    p.add_argument("--reward-set", type=parse_reward_set, nargs="*", default=[], metavar="KEY=VALUE",
                   help="reward constants over the reward's defaults, e.g. c2_local=15 (netm_jax.rewards.RewardConfig)")
    p.add_argument("--dynamics", choices=("kinematic", "physics"), default="kinematic")
    p.add_argument("--target-entropy", type=float, default=None,
                   help="SAC's target entropy in nats (agent.target_entropy; default -|A| = -3)")
    p.add_argument("--no-backup-entropy", action="store_true",
                   help="the critic's target without SAC's entropy term (agent.backup_entropy=false)")
    p.add_argument("--keep-going", action="store_true",
                   help="train on past the solve (to --episodes or --budget-s): does accuracy hold after its peak?")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="any config field over the flags' (netm-jax train's --set), e.g. agent.critic_lr=3e-4")
    p.add_argument("--out", default="benchmarks/results/time_to_solve.json")
    args = p.parse_args(argv)
    # Every setting's config (a bad --reward-set or --set stops here, before anything is compiled), and the
    # target entropy, whose range needs the action size.
    try:
        configs = [train_config(num_envs, updates, args) for num_envs, updates in args.settings]
        for cfg in configs:
            sac.target_entropy(cfg.agent, cfg.env.action_size)
    except ConfigError as err:
        raise SystemExit(f"time_to_solve: {err}") from None
    device = jax.devices()[0]
    meta = {"device": getattr(device, "device_kind", device.platform), "jax": jax.__version__, "python": platform.python_version(),
            "target_accuracy": PAPER_BEST, "target_safe_rate": SAFE, "reward_label": reward_label(args),
            **{k: v for k, v in vars(args).items() if k not in ("settings", "out")}}  # fmt: skip
    rows = []
    for cfg in configs:
        rows.append(solve(cfg, args))
        print(json.dumps(rows[-1]), flush=True)
        with open(args.out, "w") as f:  # after every setting: a cut call keeps what it measured
            json.dump({"meta": meta, "rows": rows}, f, indent=2)
    print(f"\n# Time to solve, dynamic scenario, {reward_label(args)}, SAC, {configs[0].seeds} seeds ({meta['device']})\n")
    print("| envs per agent | updates per step | solved | time (compile incl.) | first call | episodes | last-100 accuracy | safe rate |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        t = f"{r['solved_s_incl_compile']:.0f} s" if r["solved"] else f"not in {r['wall_s']:.0f} s"
        print(f"| {r['num_envs']} | {r['updates_per_step']} | {'yes' if r['solved'] else 'no'} | {t} | {r['first_call_s_incl_compile']:.0f} s | "
              f"{r['episodes']} | {100 * r['last100_accuracy']:.2f} % | {100 * r['last100_safe_rate']:.2f} % |")  # fmt: skip


if __name__ == "__main__":
    main()
