"""CPU training speed: our SAC on the CPU backend against Stable-Baselines3's SAC on our Gymnasium
wrapper of the same environment, same machine, same run.

    pip install -e '.[bench]'          # torch 2.13.0 (the CPU build on disk) and stable-baselines3
    python benchmarks/cpu_vs_sb3.py --out benchmarks/results/cpu_vs_sb3.json

Matched settings: one agent, one environment, SAC with 256x256 actor and critics, batch 64, one
gradient update per environment step after a 1,000-step random warm-up, replay 100,000, static
scenario, OSR, physics dynamics (the CPU backend's default). Both are timed over the same number
of environment steps after the warm-up (ours after its compiling first episodes). Ours also with
several seeds side by side (one env each, vmapped learner), which SB3 runs as separate processes.
Prints a Markdown table and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import time

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402  (before jax starts)

apply_cpu_flags()

import jax  # noqa: E402

from netm_jax import envs, runner, sharding  # noqa: E402
from netm_jax.agents.config import AgentConfig  # noqa: E402
from netm_jax.replay import ReplayConfig  # noqa: E402
from netm_jax.train_config import TrainConfig  # noqa: E402
from timing import cpu_machine, first_and_steady  # noqa: E402  (benchmarks/timing.py)

WARMUP = 1000


def ours(seeds: int, timed_episodes: int, dynamics: str) -> dict:
    """Episodes 1-10 are the random warm-up (and compile); the last ``timed_episodes`` are timed."""
    warm = WARMUP // 100 + 2  # warm-up episodes, then two more so the update path is compiled and warm
    cfg = TrainConfig(env=envs.make_config("static", "osr", "cpu", dynamics=dynamics), agent=AgentConfig(algo="sac"),
                      replay=ReplayConfig(capacity=100_000), seeds=seeds, episodes=warm + timed_episodes,
                      warmup_steps=WARMUP, chunk_episodes=1)  # fmt: skip
    stamps = []

    def on_chunk(done, n, ts, metrics):
        jax.block_until_ready(metrics)
        stamps.append((done, time.perf_counter()))
        return False

    runner._run_cpu(cfg, on_chunk, runner.initial_state(cfg, None), 0)
    (d0, t0), (d1, t1) = stamps[warm - 1], stamps[-1]
    steps = (d1 - d0) * cfg.env.episode_length * seeds
    return {"impl": "netm-jax (cpu backend)", "seeds": seeds, "env_steps_timed": steps, "seconds": t1 - t0, "env_steps_per_s": steps / (t1 - t0)}


def ours_mjx(seeds: int, timed_episodes: int, dynamics: str) -> dict:
    """The MJX backend on the CPU: the whole episode one jitted scan (no Python per step)."""
    import jax.numpy as jnp

    from netm_jax.train import make_chunk

    cfg = TrainConfig(env=envs.make_config("static", "osr", "mjx", dynamics=dynamics), agent=AgentConfig(algo="sac"),
                      replay=ReplayConfig(capacity=100_000), seeds=seeds, warmup_steps=0)  # fmt: skip
    init, run = make_chunk(cfg)
    ts = jax.jit(jax.vmap(init))(runner.seed_keys(cfg), jnp.arange(seeds))
    # Updates from the first step (warm-up 0: the same work per step as after it); the first call compiles.
    _, _, dt = first_and_steady(sharding.jit_chunk(run), ts, timed_episodes)
    steps = timed_episodes * cfg.env.episode_length * seeds
    return {"impl": "netm-jax (mjx backend on the CPU)", "seeds": seeds, "env_steps_timed": steps, "seconds": dt, "env_steps_per_s": steps / dt}


def sb3(timed_steps: int, dynamics: str) -> dict:
    import gymnasium
    import stable_baselines3
    import torch

    import netm_jax.envs.gym  # noqa: F401  (registers the ids)

    env = gymnasium.make("NetmPanda-static-v0", reward="osr", dynamics=dynamics)
    model = stable_baselines3.SAC("MlpPolicy", env, policy_kwargs={"net_arch": [256, 256]}, batch_size=64, train_freq=1,
                                  gradient_steps=1, learning_starts=WARMUP, buffer_size=100_000, learning_rate=1.5e-4,
                                  gamma=0.99, tau=0.001, device="cpu", seed=0, verbose=0)  # fmt: skip
    model.learn(WARMUP + 200)  # the warm-up, then 200 updating steps before the clock starts
    t0 = time.perf_counter()
    model.learn(timed_steps, reset_num_timesteps=False)
    dt = time.perf_counter() - t0
    return {"impl": f"stable-baselines3 {stable_baselines3.__version__} (torch {torch.__version__}, {torch.get_num_threads()} threads)",
            "seeds": 1, "env_steps_timed": timed_steps, "seconds": dt, "env_steps_per_s": timed_steps / dt}  # fmt: skip


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=3, help="episodes of 100 steps timed, each side")
    p.add_argument("--seeds", type=int, nargs="*", default=[1, 4], help="our side's agent counts")
    p.add_argument("--dynamics", default="physics")
    p.add_argument("--mjx", action="store_true", help="also time our MJX backend on the CPU")
    p.add_argument("--out", default="cpu_vs_sb3.json")
    p.add_argument("--profile", type=int, metavar="AGENTS",
                   help="instead: our CPU backend's run at this many agents under cProfile, the top functions by own time "
                        "(where a step's time goes; benchmarks/NOTES.md, session 12)")  # fmt: skip
    args = p.parse_args(argv)
    if args.profile:
        import cProfile
        import pstats

        prof = cProfile.Profile()
        prof.enable()
        row = ours(args.profile, args.episodes, args.dynamics)
        prof.disable()
        print(f"{row['env_steps_per_s']:.0f} env steps/s under the profiler ({cpu_machine()}); {row['env_steps_timed']} steps timed, "
              f"{WARMUP // 100 + 2 + args.episodes} episodes profiled")  # fmt: skip
        pstats.Stats(prof).sort_stats("tottime").print_stats(16)
        return
    rows = [sb3(args.episodes * 100, args.dynamics)]
    rows += [ours(s, args.episodes, args.dynamics) for s in args.seeds]
    if args.mjx:
        rows += [ours_mjx(s, args.episodes, args.dynamics) for s in args.seeds]
    base = rows[0]["env_steps_per_s"]
    for r in rows:
        r["ratio_over_sb3"] = r["env_steps_per_s"] / base
    result = {"machine": cpu_machine(), "jax": jax.__version__,
              "dynamics": args.dynamics, "rows": rows}  # fmt: skip
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
    print(f"# SAC training on CPU ({result['machine']}, {args.dynamics} dynamics)\n")
    print("| implementation | agents | env steps timed | env steps/s | over SB3 |\n|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['impl']} | {r['seeds']} | {r['env_steps_timed']:,} | {r['env_steps_per_s']:,.0f} | {r['ratio_over_sb3']:.2f}x |")


if __name__ == "__main__":
    main()
