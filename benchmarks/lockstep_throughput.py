"""Runs in one program (netm_jax.lockstep) against the same runs one after another, same process.

    python benchmarks/lockstep_throughput.py --out $OUT/lockstep.json                         # GPU: Table 2's 6 non-NETM programs
    python benchmarks/lockstep_throughput.py --runs sac:uniform ddpg:uniform --seeds 1 --capacity 2000 --out /tmp/l.json  # CPU

Each run is a Table 2 program (``experiments.table2.runs``, the paper preset: both scenarios in
one run, PER's alpha sweep inside it) at ``--seeds`` seeds per group. Each is timed alone
(``make_episodes``, a first compiling call then a steady one of ``--episodes`` episodes), then all
of them in one ``make_lockstep`` program, timed the same way. The grid run one after another costs
the sum of the alone times; the figure that matters for issue 7's target 4 is that sum over the
lockstep time, at the protocol (one env and one update per agent per step). NETM runs are left
out by default: their GAIL rounds run between episodes as calls of their own in both cases, and
their pre-fill rolls the scripted expert first. Prints a Markdown table and writes JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402  (before jax starts)

apply_cpu_flags()

import jax  # noqa: E402

from experiments import grid, table2  # noqa: E402
from netm_jax import lockstep, sharding  # noqa: E402
from netm_jax.envs import DYNAMICS  # noqa: E402
from netm_jax.runner import initial_state  # noqa: E402
from netm_jax.train import make_env, make_episodes, make_learner  # noqa: E402
from timing import cpu_machine, first_and_steady  # noqa: E402  (benchmarks/timing.py)

DEFAULT_RUNS = ("sac:uniform", "ddpg:uniform", "sac:per", "ddpg:per", "sac:ntm", "ddpg:ntm")


def configs(runs, seeds: int, capacity: int, dynamics: str = "kinematic", fk: str | None = None):
    """Table 2's runs by ALGO:REPLAY, the paper preset at these shapes (``fk`` None: the preset's)."""
    paper = grid.PRESETS["paper"]
    preset = dataclasses.replace(paper, seeds=seeds, capacity=capacity, dynamics=dynamics, fk=fk or paper.fk)
    by_key = {f"{algo}:{replay}": cfg for _, (algo, replay, _, _), cfg in table2.runs(preset, table2.ALPHAS["paper"])}
    bad = [r for r in runs if r not in by_key]
    if bad:
        raise SystemExit(f"--runs {' '.join(bad)}: expected ALGO:REPLAY among {', '.join(sorted(by_key))}")
    return [by_key[r] for r in runs]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", nargs="+", default=list(DEFAULT_RUNS), metavar="ALGO:REPLAY")
    p.add_argument("--seeds", type=int, default=3, help="seeds per group (Table 2: 3; a run holds 2 scenarios x this, PER x3 alphas)")
    p.add_argument("--capacity", type=int, default=grid.PRESETS["paper"].capacity, help="replay capacity per agent")
    p.add_argument("--episodes", type=int, default=2, help="episodes per timed call (100 steps each)")
    p.add_argument("--dynamics", choices=DYNAMICS, default="kinematic", help="the env's (Table 2: kinematic)")
    p.add_argument("--skip-alone", action="store_true", help="time the one program only (shared and, where it differs, unshared)")
    p.add_argument("--shared-only", action="store_true", help="leave out the unshared program too (an A/B of flags needs one program a leg)")
    p.add_argument("--out", default="lockstep_throughput.json")
    args = p.parse_args(argv)
    if args.seeds < 1 or args.episodes < 1 or args.capacity < 64:
        p.error("--seeds and --episodes must be >= 1, --capacity >= 64 (the batch)")
    cfgs = configs(args.runs, args.seeds, args.capacity, args.dynamics)
    steps = cfgs[0].env.episode_length * args.episodes  # sequential env steps per timed call
    rows = []
    for name, cfg in zip([] if args.skip_alone else args.runs, cfgs):
        _, run = make_episodes(cfg)
        _, first, dt = first_and_steady(sharding.jit_chunk(run), initial_state(cfg), args.episodes)
        rows.append({"run": name, "agents": cfg.seeds, "compile_and_first_s": first, "ms_per_step": 1000 * dt / steps})
        print(f"{name} alone: {rows[-1]['ms_per_step']:.3f} ms a step ({cfg.seeds} agents), first call {first:.1f} s", file=sys.stderr)
    def time_lockstep(label, share):
        _, run = lockstep.make_lockstep(cfgs, share=share)
        states = tuple(initial_state(c) for c in cfgs)
        _, first, dt = first_and_steady(lockstep.jit_run(run), states, args.episodes)
        print(f"{label}: {1000 * dt / steps:.3f} ms a step, first call {first:.1f} s", file=sys.stderr)
        return {"run": label, "agents": sum(c.seeds for c in cfgs), "compile_and_first_s": first, "ms_per_step": 1000 * dt / steps}

    together = time_lockstep("one program", True)
    # Runs of one algorithm share one act and one update (lockstep.share_groups); the same program
    # with each run on its own measures what that sharing is worth, in the same process.
    obs_size = make_env(cfgs[0]).observation_size  # one env: the runs share it (lockstep.check_shared_env)
    learners = [make_learner(c, obs_size, None) for c in cfgs]
    n_groups = len(lockstep.share_groups(learners))
    unshared = time_lockstep("one program, each run its own act and update", False) if n_groups < len(cfgs) and not args.shared_only else None
    alone = sum(r["ms_per_step"] for r in rows)
    device = jax.devices()[0]
    card = getattr(device, "device_kind", device.platform) if device.platform != "cpu" else f"cpu ({cpu_machine()})"
    result = {"meta": {"card": card, "jax": jax.__version__, "episodes_per_call": args.episodes, "capacity": args.capacity,
                       "seeds_per_group": args.seeds, "dynamics": cfgs[0].env.dynamics},
              "alone": rows, "lockstep": together, "lockstep_unshared": unshared, "share_groups": n_groups,
              "sum_alone_ms_per_step": alone, "speedup_over_one_after_another": alone / together["ms_per_step"] if rows else None,
              "sharing_speedup": unshared["ms_per_step"] / together["ms_per_step"] if unshared else None,
              "compile_sum_alone_s": sum(r["compile_and_first_s"] for r in rows)}  # fmt: skip
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
    print(f"# Runs in one program vs one after another, on {card} ({cfgs[0].env.dynamics}, {args.episodes} episodes a call)\n")
    print("| run | agents | ms per env step | first call (compile) s |\n|---|---|---|---|")
    for r in rows + [together] + ([unshared] if unshared else []):
        print(f"| {r['run']} | {r['agents']} | {r['ms_per_step']:.3f} | {r['compile_and_first_s']:.1f} |")
    if rows:
        print(f"| **one after another (sum)** | {sum(r['agents'] for r in rows)} | **{alone:.3f}** | {result['compile_sum_alone_s']:.1f} |")
        print(f"\nOne program: {result['speedup_over_one_after_another']:.2f}x the steps/s of the runs one after another.")
    if unshared:
        print(f"\nSharing one act and one update among each algorithm's runs ({n_groups} groups of {len(cfgs)} runs): "
              f"{result['sharing_speedup']:.2f}x the steps/s of the same program with each run on its own.")


if __name__ == "__main__":
    main()
