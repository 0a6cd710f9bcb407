"""The CPU backend's environment step alone: ``PandaCpuEnv.step_many`` on a batch of states (what
the CPU training loop calls once a step for all its agents), milliseconds a call, by state count.

    python benchmarks/cpu_env_step.py --states 1 4 8 --out benchmarks/results/cpu_env_step.json

Static scenario, OSR, random actions in the action box; the episode's end is not special-cased
(the states keep stepping past 100 steps, which costs the same). Prints a Markdown table and writes
JSON. Run it at two commits to compare a change (each a fresh process on the same machine).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time

import numpy as np

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402  (before jax starts)

apply_cpu_flags()

import jax  # noqa: E402

from netm_jax import envs  # noqa: E402
from netm_jax.envs.cpu_env import stack_states  # noqa: E402
from timing import cpu_machine  # noqa: E402  (benchmarks/timing.py)


def time_step(n: int, dynamics: str, calls: int) -> dict:
    env = envs.from_config(envs.make_config("static", "osr", "cpu", dynamics=dynamics))
    states = stack_states([env.reset(jax.random.PRNGKey(i)) for i in range(n)])
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (calls + 20, n, env.action_size))
    for a in actions[:20]:  # compile and warm
        states = env.step_many(states, a)
    t0 = time.perf_counter()
    for a in actions[20:]:
        states = env.step_many(states, a)
    ms = (time.perf_counter() - t0) / calls * 1e3
    return {"states": n, "dynamics": dynamics, "calls": calls, "ms_per_call": ms, "ms_per_state": ms / n}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--states", type=int, nargs="+", default=[1, 4, 8])
    p.add_argument("--dynamics", choices=envs.DYNAMICS, default="physics")
    p.add_argument("--calls", type=int, default=300)
    p.add_argument("--out", default="cpu_env_step.json")
    args = p.parse_args(argv)
    for flag, v in (("--states", min(args.states)), ("--calls", args.calls)):
        if v < 1:
            p.error(f"{flag} {v}: allowed >= 1")
    rows = [time_step(n, args.dynamics, args.calls) for n in args.states]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    result = {"machine": cpu_machine(), "jax": jax.__version__, "commit": commit, "rows": rows}
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
    print(f"# The CPU backend's step_many ({result['machine']}, {args.dynamics}, commit {commit})\n")
    print("| states | ms a call | ms a state |\n|---|---|---|")
    for r in rows:
        print(f"| {r['states']} | {r['ms_per_call']:.2f} | {r['ms_per_state']:.3f} |")


if __name__ == "__main__":
    main()
