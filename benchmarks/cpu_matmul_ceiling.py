"""The CPU's matmul ceiling for the SAC update's shapes, beside which cpu_update.py's GFLOP/s reads.

The CPU learner's update is mostly matmuls (``cpu_update.py --ops``); this times the update's largest one,
a batch of 64 rows through a 256 x 256 layer for each agent (``[agents, 64, 256] x [agents, 256, 256]``),
as a chain of 20 in one jitted program so that dispatch does not count: the rate XLA's CPU dot reaches on
these shapes, an upper bound for the update's whole program. Each leg runs in a fresh process, since the
core count and XLA's CPU devices are fixed when jax starts:

- all cores, 1 device: how the learner runs at one agent (XLA's thread pool over every core);
- all cores, 2 devices: the agents split over two CPU devices (one a core on a 2-core machine, the command line's default);
- 1 core, 1 device: the process pinned to one core (``os.sched_setaffinity``, Linux), what the other cores add.

Each leg is named by the cores it had ("2 cores, 1 device" on a 2-core machine).

    python benchmarks/cpu_matmul_ceiling.py --agents 1 8 --out benchmarks/results/cpu_matmul_ceiling.json

``--agents 1 2`` reads what the second core adds to two independent chains (one a device, or both on one);
``--rows 32 64 128 256`` the dot's rate by batch (the update's is 64).
``--forms batched separate``: each agent's chain also as dots of its own in the one program (``[rows, 256] x
[256, 256]``, independent of the other agents'), one device: whether XLA runs independent dots side by side.

Prints a Markdown table (minimum and median over ``--reps`` calls) and writes JSON.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys

ROWS, WIDTH, CHAIN = 64, 256, 20  # the update's batch and hidden width (cpu_vs_sb3.py's settings); --rows changes ROWS
LEGS = ((0, 1), (0, 2), (1, 1))  # (cores, devices); cores 0: all the process may use
FORMS = ("batched", "separate")  # the agents' chains as one batched dot a link, or a dot each


def leg_name(cores: int, devices: int) -> str:
    return f"{cores} core{'s' * (cores != 1)}, {devices} device{'s' * (devices != 1)}"


def child(cores: int, devices: int, agents: int, reps: int, rows: int = ROWS, form: str = "batched") -> dict:
    """One leg, in this process (before jax starts)."""
    if cores:
        os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[:cores])
    from netm_jax.xla_flags import HOST_DEVICES_FLAG, apply_cpu_flags

    apply_cpu_flags()
    flags = [f for f in os.environ["XLA_FLAGS"].split() if not f.startswith(HOST_DEVICES_FLAG)]
    os.environ["XLA_FLAGS"] = " ".join(flags + [f"{HOST_DEVICES_FLAG}={devices}"])  # the leg's count, not the caller's
    import time

    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    def chain(a, w):
        if form == "separate":  # each agent's links its own dots: nothing ties one agent's to another's
            return jnp.stack([chain_one(a[i], w[i]) for i in range(agents)])
        for _ in range(CHAIN):  # tanh keeps the values bounded; its cost is small beside the dot's
            a = jnp.tanh(jnp.einsum("bij,bjk->bik", a, w) * 0.01)
        return a

    def chain_one(a, w):
        for _ in range(CHAIN):
            a = jnp.tanh((a @ w) * 0.01)
        return a

    k1, k2 = jax.random.split(jax.random.PRNGKey(0))
    a, w = jax.random.normal(k1, (agents, rows, WIDTH)), jax.random.normal(k2, (agents, WIDTH, WIDTH))
    if devices > 1:
        if agents % devices:
            raise SystemExit(f"--agents: {agents} does not split over {devices} devices")
        sharding = NamedSharding(Mesh(np.array(jax.devices()[:devices]), ("agents",)), PartitionSpec("agents"))
        a, w = jax.device_put(a, sharding), jax.device_put(w, sharding)
    f = jax.jit(chain)
    jax.block_until_ready(f(a, w))
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(f(a, w))
        times.append(time.perf_counter() - t0)
    flop = 2.0 * agents * rows * WIDTH * WIDTH * CHAIN
    t_min, t_med = min(times), float(np.median(times))
    used = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"leg": leg_name(used, devices), "cores": used, "devices": devices, "agents": agents, "rows": rows, "form": form, "ms_min": t_min * 1e3,
            "ms_median": t_med * 1e3, "gflops_at_min": flop / t_min / 1e9, "gflops_at_median": flop / t_med / 1e9}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agents", type=int, nargs="+", default=[1, 8])
    parser.add_argument("--rows", type=int, nargs="+", default=[ROWS], help=f"the dots' batch rows, each in turn (default {ROWS}, the update's)")
    parser.add_argument("--forms", nargs="+", choices=FORMS, default=["batched"],
                        help="the agents' chains as batched dots (default) and/or separate dots, one device")  # fmt: skip
    parser.add_argument("--reps", type=int, default=30, help="timed calls per leg (default 30)")
    parser.add_argument("--out", help="JSON file to write")
    parser.add_argument("--child", nargs=4, type=int, metavar=("CORES", "DEVICES", "AGENTS", "ROWS"), help=argparse.SUPPRESS)
    parser.add_argument("--child-form", choices=FORMS, default="batched", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.reps < 1 or any(n < 1 for n in args.agents + args.rows):
        parser.error("--reps, --agents and --rows must be at least 1")
    if args.child:
        cores, devices, agents, rows = args.child
        print(json.dumps(child(cores, devices, agents, args.reps, rows, args.child_form)))
        return 0
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from timing import cpu_machine

    legs = []
    for n_rows, agents, form, (cores, devices) in itertools.product(args.rows, args.agents, args.forms, LEGS):
        if agents % devices or (cores and not hasattr(os, "sched_setaffinity")) or (form == "separate" and devices > 1):
            continue  # the agents do not split; no pinning on this system; separate dots are one device's question
        cmd = [sys.executable, os.path.abspath(__file__), "--reps", str(args.reps), "--child", str(cores), str(devices), str(agents), str(n_rows),
               "--child-form", form]  # fmt: skip
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode:
            sys.stderr.write(done.stderr)
            return done.returncode
        legs.append(json.loads(done.stdout.strip().splitlines()[-1]))
    machine = cpu_machine()
    print(f"# The CPU's matmul ceiling for the SAC update's shapes ({machine})\n")
    print(f"A chain of {CHAIN} `[agents, rows, {WIDTH}] x [agents, {WIDTH}, {WIDTH}]` dots in one program (form batched; "
          f"separate: each agent's chain `[rows, {WIDTH}] x [{WIDTH}, {WIDTH}]` dots of its own); {args.reps} calls a leg, "
          "each leg a fresh process.\n")
    print("| rows | agents | form | leg | ms a call, min | median | GFLOP/s at min | at median |")
    print("|---|---|---|---|---|---|---|---|")
    for r in legs:
        print(f"| {r['rows']} | {r['agents']} | {r['form']} | {r['leg']} | {r['ms_min']:.2f} | {r['ms_median']:.2f} | "
              f"{r['gflops_at_min']:.1f} | {r['gflops_at_median']:.1f} |")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"machine": machine, "rows": args.rows, "forms": args.forms, "width": WIDTH, "chain": CHAIN, "reps": args.reps, "legs": legs}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
