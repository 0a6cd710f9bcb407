"""CPU training speed: our SAC on the CPU backend against Stable-Baselines3's SAC on our Gymnasium
wrapper of the same environment, same machine, same run.

    pip install -e '.[bench]'          # torch 2.13.0 (the CPU build on disk) and stable-baselines3
    python benchmarks/cpu_vs_sb3.py --out benchmarks/results/cpu_vs_sb3.json

Matched settings: one agent, one environment, SAC with 256x256 actor and critics, batch 64, one
gradient update per environment step after a 1,000-step random warm-up, replay 100,000, static
scenario, OSR, physics dynamics (the CPU backend's default). Both are timed over the same number
of environment steps after the warm-up (ours after its compiling first episodes). Ours in both of
its CPU loops (``--loops``, ``TrainConfig.cpu_loop``): the host loop, MuJoCo C stepped from Python
between jitted calls, and the jitted one, each episode one program with MuJoCo C through a
callback (``netm_jax/envs/callback_env.py``). Ours also with
several seeds side by side (one env each, vmapped learner), which SB3 runs as separate processes;
``--devices`` runs each of those on one XLA device (the one-device program) and split over one CPU device
per core (the command line's default since session 23: ``netm_jax/xla_flags.py``), both in this process.
SB3 is also timed as ``--sb3-procs`` processes side by side (default: one per core, one torch thread
each), the way it runs several seeds: the fair baseline for our several agents in one process.
Prints a Markdown table and writes JSON. ``--parts`` adds a second table: one environment step
and one SAC update, each side alone, and what remains of a whole step (where the ratio's limit is).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import time

import numpy as np

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402  (before jax starts)

apply_cpu_flags(host_devices=True)  # one CPU device per core, as the command line has; --devices 1 uses one

import jax  # noqa: E402

from netm_jax import envs, runner, sharding, train_loops  # noqa: E402
from netm_jax.agents.config import AgentConfig  # noqa: E402
from netm_jax.replay import ReplayConfig  # noqa: E402
from netm_jax.train_config import TrainConfig  # noqa: E402
from netm_jax.validation import ConfigError  # noqa: E402
from timing import cpu_machine, first_and_steady  # noqa: E402  (benchmarks/timing.py)

WARMUP = 1000


def ours(seeds: int, timed_episodes: int, dynamics: str, devices: int = 1, loop: str = "host") -> dict:
    """Episodes 1-10 are the random warm-up (and compile); the last ``timed_episodes`` are timed.
    ``devices``: the CPU devices the seeds split over (0: all that divide them, as ``--devices`` says).
    ``loop``: ``TrainConfig.cpu_loop``, the host loop or the jitted one (one program a chunk of one episode)."""
    warm = WARMUP // 100 + 2  # warm-up episodes, then two more so the update path is compiled and warm
    cfg = TrainConfig(env=envs.make_config("static", "osr", "cpu", dynamics=dynamics), agent=AgentConfig(algo="sac"),
                      replay=ReplayConfig(capacity=100_000), seeds=seeds, episodes=warm + timed_episodes,
                      warmup_steps=WARMUP, chunk_episodes=1, cpu_loop=loop)  # fmt: skip
    mesh = sharding.seed_mesh(seeds, devices)
    stamps = []

    def on_chunk(done, n, ts, metrics):
        jax.block_until_ready(metrics)
        stamps.append((done, time.perf_counter()))
        return False

    train_loops.training_loop(cfg)(cfg, on_chunk, runner.initial_state(cfg, None, mesh=mesh), 0, mesh=mesh)
    (d0, t0), (d1, t1) = stamps[warm - 1], stamps[-1]
    steps = (d1 - d0) * cfg.env.episode_length * seeds
    return {"impl": "netm-jax (cpu backend)" if loop == "host" else "netm-jax (cpu backend, jitted loop)", "seeds": seeds, "devices": 1 if mesh is None else mesh.size, "env_steps_timed": steps,
            "seconds": t1 - t0, "env_steps_per_s": steps / (t1 - t0)}  # fmt: skip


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


def sb3_warm(dynamics: str):
    """SB3's model after its warm-up and 200 updating steps, ready to time."""
    _, model = _sb3_model(dynamics)
    model.learn(WARMUP + 200)
    return model


def sb3(model, timed_steps: int) -> dict:
    import stable_baselines3
    import torch

    t0 = time.perf_counter()
    model.learn(timed_steps, reset_num_timesteps=False)
    dt = time.perf_counter() - t0
    return {"impl": f"stable-baselines3 {stable_baselines3.__version__} (torch {torch.__version__}, {torch.get_num_threads()} threads)",
            "seeds": 1, "env_steps_timed": timed_steps, "seconds": dt, "env_steps_per_s": timed_steps / dt}  # fmt: skip


def _sb3_worker(conn, barrier, dynamics: str, threads: int):
    """One SB3 process of --sb3-procs: warms its model, then times the steps each message asks for,
    starting with the others (the barrier), and sends back its (start, end) on the shared clock."""
    import torch

    torch.set_num_threads(threads)
    model = sb3_warm(dynamics)
    conn.send("ready")
    while (steps := conn.recv()) is not None:
        barrier.wait()
        t0 = time.perf_counter()  # CLOCK_MONOTONIC: one clock for every process of the machine
        model.learn(steps, reset_num_timesteps=False)
        conn.send((t0, time.perf_counter()))


class Sb3Processes:
    """``n`` SB3 trainings side by side, each its own process and model, timed over the same steps."""

    def __init__(self, n: int, dynamics: str):
        ctx = multiprocessing.get_context("spawn")
        self.n, self.threads = n, max(1, (os.cpu_count() or 1) // n)
        barrier = ctx.Barrier(n)
        self.conns, self.procs = [], []
        for _ in range(n):
            here, there = ctx.Pipe()
            proc = ctx.Process(target=_sb3_worker, args=(there, barrier, dynamics, self.threads), daemon=True)
            proc.start()
            self.conns.append(here)
            self.procs.append(proc)
        for c in self.conns:
            if c.recv() != "ready":
                raise RuntimeError("an SB3 process did not start")

    def time(self, steps: int) -> dict:
        import stable_baselines3
        import torch

        for c in self.conns:
            c.send(steps)
        spans = [c.recv() for c in self.conns]
        dt = max(t1 for _, t1 in spans) - min(t0 for t0, _ in spans)
        return {"impl": f"stable-baselines3 {stable_baselines3.__version__} (torch {torch.__version__}), {self.n} processes side by side, "
                        f"{self.threads} thread{'s' if self.threads > 1 else ''} each",
                "seeds": self.n, "env_steps_timed": steps * self.n, "seconds": dt, "env_steps_per_s": steps * self.n / dt}  # fmt: skip

    def close(self):
        for c in self.conns:
            c.send(None)
        for p in self.procs:
            p.join(timeout=30)


def _sb3_model(dynamics: str):
    import gymnasium
    import stable_baselines3

    import netm_jax.envs.gym  # noqa: F401  (registers the ids)

    env = gymnasium.make("NetmPanda-static-v0", reward="osr", dynamics=dynamics)
    model = stable_baselines3.SAC("MlpPolicy", env, policy_kwargs={"net_arch": [256, 256]}, batch_size=64, train_freq=1,
                                  gradient_steps=1, learning_starts=WARMUP, buffer_size=100_000, learning_rate=1.5e-4,
                                  gamma=0.99, tau=0.001, device="cpu", seed=0, verbose=0)  # fmt: skip
    return env, model


def _ms(f, calls: int) -> float:
    for _ in range(10):  # warm (and compile)
        f()
    t0 = time.perf_counter()
    for _ in range(calls):
        f()
    return (time.perf_counter() - t0) / calls * 1e3


def parts(dynamics: str, calls: int) -> list:
    """A training step's two costly parts, each side alone on the same machine in the same run: one
    environment step (ours: the CPU backend's ``step_many`` at one state; SB3's: a step of the
    Gymnasium wrapper it trains on) and one SAC update at batch 64 (ours: the CPU loop's learner
    call, the add and the update in one program; SB3's: ``model.train(gradient_steps=1)`` on a filled replay)."""
    from cpu_update import time_learn  # noqa: E402  (benchmarks/cpu_update.py)
    from netm_jax.envs.cpu_env import stack_states

    env, model = _sb3_model(dynamics)
    model.learn(WARMUP + 10)  # a replay of 1,010 transitions; the update path warm
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def sb3_step():
        if any(env.step(rng.uniform(-1, 1, 3).astype(np.float32))[2:4]):  # terminated or truncated
            env.reset()

    sb3_env = _ms(sb3_step, calls)
    sb3_update = _ms(lambda: model.train(gradient_steps=1, batch_size=64), calls)
    ours_env_obj = envs.from_config(envs.make_config("static", "osr", "cpu", dynamics=dynamics))
    state = [stack_states([ours_env_obj.reset(jax.random.PRNGKey(0))])]

    def our_step():
        state[0] = ours_env_obj.step_many(state[0], rng.uniform(-1, 1, (1, 3)))

    ours_env = _ms(our_step, calls)
    ours_update = time_learn(1, calls)["ms_per_call"]
    return [{"part": "environment step", "sb3_ms": sb3_env, "ours_ms": ours_env},
            {"part": "SAC update (batch 64)", "sb3_ms": sb3_update, "ours_ms": ours_update}]  # fmt: skip


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=3, help="episodes of 100 steps timed, each side")
    p.add_argument("--seeds", type=int, nargs="*", default=[1, 4], help="our side's agent counts")
    p.add_argument("--devices", type=int, nargs="+", default=[1, 0],
                   help="our side's CPU devices, each agent count run with each (0: one per core that divides the agents; "
                        "a count that gives the same devices as one before it is run once)")  # fmt: skip
    p.add_argument("--dynamics", default="physics")
    p.add_argument("--loops", nargs="+", choices=["host", "jit"], default=["host", "jit"],
                   help="our side's cpu_loop values (TrainConfig.cpu_loop), each run at every agent count and device count")
    p.add_argument("--mjx", action="store_true", help="also time our MJX backend on the CPU")
    p.add_argument("--out", default="cpu_vs_sb3.json")
    p.add_argument("--profile", type=int, metavar="AGENTS",
                   help="instead: our CPU backend's run at this many agents under cProfile, the top functions by own time "
                        "(where a step's time goes; benchmarks/NOTES.md, session 12)")  # fmt: skip
    p.add_argument("--rounds", type=int, default=3, help="rounds of SB3 then ours, alternating (the table: median and range)")
    p.add_argument("--sb3-procs", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="also time SB3 as N processes side by side (default: one per core; 0 or 1: not)")
    p.add_argument("--parts", action="store_true",
                   help="also time a step's two parts alone, each side: one environment step and one SAC update")
    args = p.parse_args(argv)
    if args.rounds < 1:
        p.error(f"--rounds {args.rounds}: allowed >= 1")
    if args.sb3_procs < 0:
        p.error(f"--sb3-procs {args.sb3_procs}: allowed >= 0")
    try:
        ours_runs = list(dict.fromkeys((s, sharding.resolve_devices(s, d)) for s in args.seeds for d in args.devices))
    except ConfigError as e:
        p.error(f"--devices: {e}")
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
    # The machine's speed drifts (SB3 alone has read 27 to 110 env steps/s on this 2-core VM in one
    # day), so the sides alternate in rounds and each round's ratio is taken against the SB3 run just
    # before it; the table gives the median round and the range.
    model = sb3_warm(args.dynamics)
    procs = Sb3Processes(args.sb3_procs, args.dynamics) if args.sb3_procs > 1 else None
    rounds = []
    for _ in range(args.rounds):
        rows = [sb3(model, args.episodes * 100)]
        if procs is not None:
            rows.append(procs.time(args.episodes * 100))
        rows += [ours(s, args.episodes, args.dynamics, d, loop) for loop in args.loops for s, d in ours_runs]
        if args.mjx:
            rows += [ours_mjx(s, args.episodes, args.dynamics) for s in args.seeds]
        for r in rows:
            r["ratio_over_sb3"] = r["env_steps_per_s"] / rows[0]["env_steps_per_s"]
            if procs is not None:  # the baseline for several seeds: SB3 as it runs them
                r["ratio_over_sb3_procs"] = r["env_steps_per_s"] / rows[1]["env_steps_per_s"]
        rounds.append(rows)
    if procs is not None:
        procs.close()
    rows = []
    for i, first in enumerate(rounds[0]):
        same = [rnd[i] for rnd in rounds]
        pick = lambda k: sorted(r[k] for r in same)  # noqa: E731
        rows.append({**{k: first.get(k, "-") for k in ("impl", "seeds", "devices", "env_steps_timed")},
                     "env_steps_per_s": float(np.median(pick("env_steps_per_s"))),
                     "ratio_over_sb3": float(np.median(pick("ratio_over_sb3"))),
                     **({"ratio_over_sb3_procs": float(np.median(pick("ratio_over_sb3_procs")))} if procs is not None else {}),
                     "ratio_range": [pick("ratio_over_sb3")[0], pick("ratio_over_sb3")[-1]]})  # fmt: skip
    result = {"machine": cpu_machine(), "jax": jax.__version__, "dynamics": args.dynamics, "sb3_procs": args.sb3_procs,
              "rounds": rounds, "rows": rows}  # fmt: skip
    if args.parts:
        result["parts"] = parts(args.dynamics, 200)
        one = next((r for r in rows if r["impl"].startswith("netm-jax (cpu") and r["seeds"] == 1), None)
        if one is not None:  # what the two parts leave of a whole training step: acting, the replay add, the loop
            # Against the median rounds' whole step, so the rest carries the drift between the two measurements.
            per_step = {"sb3_ms": 1e3 / rows[0]["env_steps_per_s"], "ours_ms": 1e3 / one["env_steps_per_s"]}
            result["parts"].append({"part": "the rest (a whole step's ms, less the two parts)",
                                    **{k: v - sum(r[k] for r in result["parts"]) for k, v in per_step.items()}})  # fmt: skip
            result["parts"].append({"part": "a whole training step (from the rows above)", **per_step})
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
    print(f"# SAC training on CPU ({result['machine']}, {args.dynamics} dynamics)\n")
    print(f"Median of {args.rounds} rounds; each round times SB3, then ours, over the same steps.\n")
    side = procs is not None
    print("| implementation | agents | devices | env steps timed a round | env steps/s | over SB3 | range over rounds |"
          + (f" over SB3 x {args.sb3_procs} processes |" if side else "") + "\n|---|---|---|---|---|---|---|" + ("---|" if side else ""))
    for r in rows:
        lo, hi = r["ratio_range"]
        print(f"| {r['impl']} | {r['seeds']} | {r['devices']} | {r['env_steps_timed']:,} | {r['env_steps_per_s']:,.0f} | {r['ratio_over_sb3']:.2f}x | {lo:.2f}-{hi:.2f}x |"
              + (f" {r['ratio_over_sb3_procs']:.2f}x |" if side else ""))
    if args.parts:
        print("\n| one agent's part, alone | SB3 ms | ours ms | SB3 / ours |\n|---|---|---|---|")
        for r in result["parts"]:
            ratio = f"{r['sb3_ms'] / r['ours_ms']:.2f}x" if min(r["sb3_ms"], r["ours_ms"]) > 0 else "-"  # the rest can drift below 0
            print(f"| {r['part']} | {r['sb3_ms']:.2f} | {r['ours_ms']:.2f} | {ratio} |")


if __name__ == "__main__":
    main()
