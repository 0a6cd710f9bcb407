"""CPU training speed: our SAC on the CPU backend against Stable-Baselines3's SAC on our Gymnasium
wrapper of the same environment, same machine, same run.

    pip install -e '.[bench]'          # torch 2.13.0 (the CPU build on disk) and stable-baselines3
    python benchmarks/cpu_vs_sb3.py --seeds 1 8 --devices 0 --rounds 3 --parts    # the README's row, about 8 minutes

Matched settings: one agent, one environment, SAC with 256x256 actor and critics, batch 64, one
gradient update per environment step after a 1,000-step random warm-up, replay 100,000, static
scenario, OSR, physics dynamics (the CPU backend's default). Both are timed over the same number
of environment steps after the warm-up (ours after its compiling first episodes). Ours in both of
its CPU loops (``--loops``, ``TrainConfig.cpu_loop``): the host loop, MuJoCo C stepped from Python
between jitted calls, and the jitted one, each episode one program with MuJoCo C through a
callback (``netm_jax/envs/callback_env.py``). Ours also with
several seeds side by side (one env each, vmapped learner), which SB3 runs as separate processes;
``--devices`` runs each of those on one XLA device (the one-device program) and split over one CPU device
per core (the command line's default: ``netm_jax/xla_flags.py``), both in this process.
SB3 is also timed as ``--sb3-procs`` processes side by side (default: one per core, one torch thread
each), the way it runs several seeds: the fair baseline for our several agents in one process.
``--parts`` adds a second table: one environment step and one SAC update, each side alone, and what
remains of a whole step (where the ratio's limit is). Writes ``benchmarks/results/cpu_vs_sb3/<card>.{md,json}``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags(host_devices=True)  # one CPU device per core, as the command line has; --devices 1 uses one

import jax

from netm_jax import envs, host_loop, sharding, train
from netm_jax.agents.config import AgentConfig
from netm_jax.replay import ReplayConfig
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError
from common import Results, add_results_arg, cpu_machine
from sb3_baseline import WARMUP, Sb3Processes, sb3, sb3_model, sb3_warm


def ours(seeds: int, timed_episodes: int, dynamics: str, devices: int = 1, loop: str = "host") -> dict:
    """Episodes 1-10 are the random warm-up (and compile); the last ``timed_episodes`` are timed.
    ``devices``: the CPU devices the seeds split over (0: all that divide them, as ``--devices`` says).
    ``loop``: ``TrainConfig.cpu_loop``, the host loop or the jitted one (one program a chunk of one episode)."""
    warm = WARMUP // 100 + 2  # warm-up episodes, then two more so the update path is compiled and warm
    cfg = TrainConfig(
        env=envs.make_config("static", "osr", "cpu", dynamics=dynamics),
        agent=AgentConfig(algo="sac"),
        replay=ReplayConfig(capacity=100_000),
        seeds=seeds,
        episodes=warm + timed_episodes,
        warmup_steps=WARMUP,
        chunk_episodes=1,
        cpu_loop=loop,
    )
    mesh = sharding.seed_mesh(seeds, devices)
    stamps = []

    def on_chunk(done, n, ts, metrics):
        jax.block_until_ready(metrics)
        stamps.append((done, time.perf_counter()))
        return False

    host_loop.run_episodes(cfg, on_chunk, train.initial_state(cfg, None, mesh=mesh), 0, mesh=mesh)
    (d0, t0), (d1, t1) = stamps[warm - 1], stamps[-1]
    steps = (d1 - d0) * cfg.env.episode_length * seeds
    return {
        "impl": "netm-jax (cpu backend)" if loop == "host" else "netm-jax (cpu backend, jitted loop)",
        "seeds": seeds,
        "devices": 1 if mesh is None else mesh.size,
        "env_steps_timed": steps,
        "seconds": t1 - t0,
        "env_steps_per_s": steps / (t1 - t0),
    }


def _ms(f, calls: int) -> float:
    for _ in range(10):  # warm (and compile)
        f()
    t0 = time.perf_counter()
    for _ in range(calls):
        f()
    return (time.perf_counter() - t0) / calls * 1e3


def _learn_ms(calls: int, capacity: int = 100_000) -> float:
    """Milliseconds of the CPU loop's learner call past the warm-up at one agent: one transition into the replay
    and one SAC update (``cpu_loop.learner_call``, keep="always")."""
    import jax.numpy as jnp

    from netm_jax.agents.base import Transition
    from netm_jax.cpu_loop import learner_call
    from netm_jax.learner import make_learner

    cfg = TrainConfig(
        env=envs.make_config("static", "osr", "cpu"),
        agent=AgentConfig(algo="sac"),
        replay=ReplayConfig(capacity=capacity),
        seeds=1,
        warmup_steps=0,
    )
    learn = learner_call(make_learner(cfg, cfg.env.observation_size, None), keep="always")
    obs = jnp.zeros((1, 1, cfg.env.observation_size))
    tr = Transition(obs, jnp.zeros((1, 1, 3)), jnp.zeros((1, 1)), obs, jnp.zeros((1, 1)))
    state = [train.initial_state(cfg, None)]
    keys = jax.random.split(jax.random.PRNGKey(0), 1)

    def call():
        state[0], _ = learn(state[0], tr, keys)
        jax.block_until_ready(state[0].env_steps)

    return _ms(call, calls)


def parts(dynamics: str, calls: int) -> list:
    """A training step's two costly parts, each side alone on the same machine in the same run: one
    environment step (ours: the CPU backend's ``step_many`` at one state; SB3's: a step of the
    Gymnasium wrapper it trains on) and one SAC update at batch 64 (ours: the CPU loop's learner
    call, the add and the update in one program; SB3's: ``model.train(gradient_steps=1)`` on a filled replay)."""
    from netm_jax.envs.cpu_env import stack_states

    env, model = sb3_model(dynamics)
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
    ours_update = _learn_ms(calls)
    return [
        {"part": "environment step", "sb3_ms": sb3_env, "ours_ms": ours_env},
        {"part": "SAC update (batch 64)", "sb3_ms": sb3_update, "ours_ms": ours_update},
    ]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=3, help="episodes of 100 steps timed, each side")
    p.add_argument("--seeds", type=int, nargs="*", default=[1, 4], help="our side's agent counts")
    p.add_argument(
        "--devices",
        type=int,
        nargs="+",
        default=[1, 0],
        help="our side's CPU devices, each agent count run with each (0: one per core that divides the agents; "
        "a count that gives the same devices as one before it is run once)",
    )
    p.add_argument("--dynamics", default="physics")
    p.add_argument(
        "--loops",
        nargs="+",
        choices=["host", "jit"],
        default=["host", "jit"],
        help="our side's cpu_loop values (TrainConfig.cpu_loop), each run at every agent count and device count",
    )
    p.add_argument(
        "--rounds", type=int, default=3, help="rounds of SB3 then ours, alternating (the table: median and range)"
    )
    p.add_argument(
        "--sb3-procs",
        type=int,
        default=os.cpu_count() or 1,
        metavar="N",
        help="also time SB3 as N processes side by side (default: one per core; 0 or 1: not)",
    )
    p.add_argument(
        "--parts",
        action="store_true",
        help="also time a step's two parts alone, each side: one environment step and one SAC update",
    )
    add_results_arg(p)
    return p


def _rounds(args, ours_runs) -> list:
    """Each round: SB3, SB3's processes side by side, then every run of ours, each with its ratios to SB3's.
    The machine's speed drifts (SB3 alone has read 27 to 110 env steps/s on a 2-core VM in one day), so the
    sides alternate in rounds and each round's ratio is taken against the SB3 run just before it."""
    model = sb3_warm(args.dynamics)
    procs = Sb3Processes(args.sb3_procs, args.dynamics) if args.sb3_procs > 1 else None
    rounds = []
    for _ in range(args.rounds):
        rows = [sb3(model, args.episodes * 100)]
        if procs is not None:
            rows.append(procs.time(args.episodes * 100))
        rows += [ours(s, args.episodes, args.dynamics, d, loop) for loop in args.loops for s, d in ours_runs]
        for r in rows:
            r["ratio_over_sb3"] = r["env_steps_per_s"] / rows[0]["env_steps_per_s"]
            if procs is not None:  # the baseline for several seeds: SB3 as it runs them
                r["ratio_over_sb3_procs"] = r["env_steps_per_s"] / rows[1]["env_steps_per_s"]
        rounds.append(rows)
    if procs is not None:
        procs.close()
    return rounds


def _medians(rounds: list) -> list:
    """Each row's median over the rounds, and its ratio's range."""
    rows = []
    for i, first in enumerate(rounds[0]):
        same = [rnd[i] for rnd in rounds]

        def pick(k):
            return sorted(r[k] for r in same)

        row = {k: first.get(k, "-") for k in ("impl", "seeds", "devices", "env_steps_timed")}
        row.update(
            env_steps_per_s=float(np.median(pick("env_steps_per_s"))),
            ratio_over_sb3=float(np.median(pick("ratio_over_sb3"))),
        )
        if "ratio_over_sb3_procs" in first:
            row["ratio_over_sb3_procs"] = float(np.median(pick("ratio_over_sb3_procs")))
        row["ratio_range"] = [pick("ratio_over_sb3")[0], pick("ratio_over_sb3")[-1]]
        rows.append(row)
    return rows


def _parts_rows(dynamics: str, rows: list) -> list:
    """The two parts alone, and what they leave of a whole training step (acting, the replay add, the loop),
    against the median rounds' whole step, so the rest carries the drift between the two measurements."""
    out = parts(dynamics, 200)
    one = next((r for r in rows if r["impl"].startswith("netm-jax (cpu") and r["seeds"] == 1), None)
    if one is not None:
        per_step = {"sb3_ms": 1e3 / rows[0]["env_steps_per_s"], "ours_ms": 1e3 / one["env_steps_per_s"]}
        rest = {k: v - sum(r[k] for r in out) for k, v in per_step.items()}
        out.append({"part": "the rest (a whole step's ms, less the two parts)", **rest})
        out.append({"part": "a whole training step (from the rows above)", **per_step})
    return out


def _markdown(args, result: dict) -> str:
    side = args.sb3_procs > 1
    lines = [
        f"SAC training, {args.dynamics} dynamics; the median of {args.rounds} rounds, each timing SB3, then ours, over "
        "the same steps.",
        "",
        "| implementation | agents | devices | env steps timed a round | env steps/s | over SB3 | "
        "range over rounds |" + (f" over SB3 x {args.sb3_procs} processes |" if side else ""),
        "|---|---|---|---|---|---|---|" + ("---|" if side else ""),
    ]
    for r in result["rows"]:
        lo, hi = r["ratio_range"]
        lines.append(
            f"| {r['impl']} | {r['seeds']} | {r['devices']} | {r['env_steps_timed']:,} | {r['env_steps_per_s']:,.0f} | "
            f"{r['ratio_over_sb3']:.2f}x | {lo:.2f}-{hi:.2f}x |"
            + (f" {r['ratio_over_sb3_procs']:.2f}x |" if side else "")
        )
    if "parts" in result:
        lines += ["", "| one agent's part, alone | SB3 ms | ours ms | SB3 / ours |", "|---|---|---|---|"]
        for r in result["parts"]:
            positive = min(r["sb3_ms"], r["ours_ms"]) > 0  # the rest can drift below 0
            ratio = f"{r['sb3_ms'] / r['ours_ms']:.2f}x" if positive else "-"
            lines.append(f"| {r['part']} | {r['sb3_ms']:.2f} | {r['ours_ms']:.2f} | {ratio} |")
    return "\n".join(lines)


def main(argv=None):
    p = _parser()
    args = p.parse_args(argv)
    if args.rounds < 1:
        p.error(f"--rounds {args.rounds}: allowed >= 1")
    if args.sb3_procs < 0:
        p.error(f"--sb3-procs {args.sb3_procs}: allowed >= 0")
    try:
        ours_runs = list(dict.fromkeys((s, sharding.resolve_devices(s, d)) for s in args.seeds for d in args.devices))
    except ConfigError as e:
        p.error(f"--devices: {e}")
    rounds = _rounds(args, ours_runs)
    rows = _medians(rounds)
    result = {
        "machine": cpu_machine(),
        "jax": jax.__version__,
        "dynamics": args.dynamics,
        "sb3_procs": args.sb3_procs,
        "rounds": rounds,
        "rows": rows,
    }
    if args.parts:
        result["parts"] = _parts_rows(args.dynamics, rows)
    out = Results("cpu_vs_sb3", args.results)
    out.save(result)
    out.write_md(_markdown(args, result))


if __name__ == "__main__":
    main()
