"""Where a training step's kernel launches go: the compiled chunk's kernels per environment step,
by part of the step, read from the optimised HLO.

    python benchmarks/kernel_census.py --out $OUT/kernel_census.json            # GPU: the figure that matters
    python benchmarks/kernel_census.py --agents 2 --unroll --out /tmp/kc.json   # CPU (its fusions differ)

At the paper's protocol the GPU is latency-bound (``../shared/gpu/ANCHORS.md``): a step costs
about the number of kernels it launches times a few microseconds, so this count is what issue 7's
targets 2 and 4 turn on. The script compiles one training chunk (one episode, ``make_chunk``,
the seeds vmapped as in training) for each ``--fk``, and counts every instruction of the
optimised module that launches work (fusions, library calls, copies; not tuples, bitcasts or
parameters), weighted by how often it runs (the ``known_trip_count`` XLA writes on each loop),
divided by the episode's steps. Parts come from the ``jax.named_scope`` labels in
``envs/mjx_env.py``, ``envs/task.py`` and ``train.py`` (ik, physics, frames, motion, distances,
task; agent_act; replay_add, replay_sample, agent_update, replay_after_update; "other": resets,
episode ends, loop bookkeeping). Loop iterations per step are counted too: on the GPU each
iteration of a loop XLA keeps as a loop costs a condition kernel and a device-to-host read.
Prints a Markdown table and writes JSON.
"""

from __future__ import annotations

import argparse
import collections
import gzip
import json
import os
import re
import sys

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402  (before jax starts)

apply_cpu_flags()

import jax  # noqa: E402

from netm_jax import envs, lockstep, sharding  # noqa: E402
from netm_jax.envs import loops  # noqa: E402
from netm_jax.envs.config import FK  # noqa: E402
from netm_jax.agents.config import AgentConfig  # noqa: E402
from netm_jax.replay import ReplayConfig  # noqa: E402
from netm_jax.runner import seed_keys  # noqa: E402
from netm_jax.train import make_chunk  # noqa: E402
from netm_jax.train_config import TrainConfig  # noqa: E402

# Most specific first: a label's kernels are those whose op_name path holds it.
PARTS = ("ik", "physics", "frames", "motion", "distances", "task", "agent_act", "replay_add", "replay_sample",
         "agent_update", "replay_after_update")  # fmt: skip
NOT_KERNELS = {"parameter", "constant", "get-tuple-element", "tuple", "bitcast", "while", "conditional", "call",
               "after-all", "add-dependency", "opt-barrier", "partition-id", "replica-id"}  # fmt: skip
_OPCODE = re.compile(r"=\s.*?\s([a-z][\w\-]*)\(")
_HEADER = re.compile(r"^(?:ENTRY\s+)?%?([\w\.\-]+)\s")


def computations(hlo: str) -> dict:
    """name -> list of instruction lines, for every computation of an HLO module's text."""
    comps, name, entry = {}, None, None
    for line in hlo.splitlines():
        if not line.startswith(" ") and line.rstrip().endswith("{") and _HEADER.match(line):
            name = _HEADER.match(line).group(1)
            comps[name] = []
            if line.startswith("ENTRY"):
                entry = name
        elif name is not None and line.startswith("  ") and " = " in line:
            comps[name].append(line.strip())
    return comps, entry


def _bare(segment: str) -> str:
    """"vmap(jit(ik))" -> "ik": a name-stack segment without the transformations around it."""
    while re.fullmatch(r"[\w\-]+\((.*)\)", segment):
        segment = re.fullmatch(r"[\w\-]+\((.*)\)", segment).group(1)
    return segment


def part_of(line: str) -> str:
    m = re.search(r'op_name="([^"]+)"', line)
    segments = {_bare(s) for s in m.group(1).split("/")} if m else set()
    return next((p for p in PARTS if p in segments), "other")


def census(hlo: str, key=part_of) -> dict:
    """Kernel executions and loop iterations of one call of the module, by part (or by ``key(line)``
    of each kernel's instruction line; a key of None leaves that kernel out)."""
    comps, entry = computations(hlo)
    kernels, loops = collections.Counter(), collections.Counter()
    unknown_trips = []

    def visit(name: str, mult: float):
        for line in comps.get(name, []):
            m = _OPCODE.search(line)
            op = m.group(1) if m else "?"
            if op == "while":
                body = re.search(r"body=%?([\w\.\-]+)", line).group(1)
                cond = re.search(r"condition=%?([\w\.\-]+)", line).group(1)
                n = re.search(r'"known_trip_count":\{"n":"(\d+)"', line)
                trips = int(n.group(1)) if n else 1
                if not n:
                    unknown_trips.append(body)
                loops[part_of(line)] += mult * trips
                visit(cond, mult * (trips + 1))
                visit(body, mult * trips)
            elif op in ("conditional", "call"):
                callees = re.findall(r"(?:to_apply=|calls=|true_computation=|false_computation=)%?([\w\.\-]+)", line)
                for branches in re.findall(r"branch_computations=\{([^}]*)\}", line):
                    callees += re.findall(r"%?([\w\.\-]+)", branches)
                for callee in callees:  # each branch once: an upper bound on what one call runs
                    visit(callee, mult)
            elif op not in NOT_KERNELS and key(line) is not None:
                kernels[key(line)] += mult

    visit(entry, 1.0)
    return {"kernels": dict(kernels), "loop_iterations": dict(loops), "loops_without_trip_count": unknown_trips}


CAPACITY = 10_000  # the census programs' replay capacity: a dimension no other array has


def capacity_copies(hlo: str, capacity: int = CAPACITY) -> int:
    """Copies of capacity-sized arrays in the compiled program (plain copies and copy fusions): a
    replay buffer copied instead of written in place (ring_buffer.add's note)."""
    shape = rf"\w+\[[^\]]*\b{capacity}\b[^\]]*\]\S*"
    return sum(1 for line in hlo.splitlines()
               if re.search(rf"= {shape} copy\(", line) or re.search(rf"%\S*copy\S* = {shape} fusion\(", line))  # fmt: skip


def census_config(agents: int, fk: str, dynamics: str, algo: str, replay_name: str, num_envs: int = 1) -> TrainConfig:
    return TrainConfig(env=envs.make_config("static", "osr", "mjx", dynamics=dynamics, fk=fk), agent=AgentConfig(algo=algo),
                       replay=ReplayConfig(name=replay_name, capacity=CAPACITY), seeds=agents, num_envs=num_envs, episodes=1,
                       warmup_steps=0)  # fmt: skip


def chunk_hlo(agents: int, fk: str, dynamics: str, algo: str, replay_name: str, num_envs: int = 1) -> str:
    cfg = census_config(agents, fk, dynamics, algo, replay_name, num_envs)
    init, run = make_chunk(cfg)
    ts = jax.eval_shape(jax.vmap(init), seed_keys(cfg), jax.numpy.arange(agents))
    return sharding.jit_chunk(run).lower(ts, 1).compile().as_text(), cfg.env.episode_length


def lockstep_hlo(configs, share: bool = True) -> str:
    """One episode of ``configs``' runs in one program (netm_jax.lockstep: one shared env step; ``share``:
    runs of one algorithm act and update as one batch)."""
    init, run = lockstep.make_lockstep(configs, share=share)
    # Donated, as runner.train_lockstep calls it: without, the state's buffers are copied in and out of the call.
    return lockstep.jit_run(run).lower(jax.eval_shape(init), 1).compile().as_text(), configs[0].env.episode_length


def row(label: str, hlo_and_length) -> dict:
    hlo, length = hlo_and_length
    c = census(hlo)
    per_step = {k: v / length for k, v in c["kernels"].items()}
    return {"label": label, "kernels_per_step": per_step, "total_per_step": sum(per_step.values()),
            "loop_iterations_per_step": sum(c["loop_iterations"].values()) / length,
            "loops_without_trip_count": c["loops_without_trip_count"], "replay_copies": capacity_copies(hlo)}  # fmt: skip


def save_hlo(folder: str, label: str, hlo: str) -> None:
    os.makedirs(folder, exist_ok=True)
    with gzip.open(os.path.join(folder, re.sub(r"[^\w]+", "_", label).strip("_") + ".hlo.txt.gz"), "wt") as f:
        f.write(hlo)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, default=6, help="vmapped agents (Table 2's runs: 6 a program)")
    p.add_argument("--num-envs", type=int, nargs="+", default=[1], metavar="N",
                   help="environments per agent, a row each (issue 7's num_envs regime: --agents 1 --num-envs 1 256)")
    p.add_argument("--fk", nargs="+", default=["mjx", "chain"], choices=list(FK))
    p.add_argument("--dynamics", default="kinematic", choices=["kinematic", "physics"])
    p.add_argument("--algo", default="sac", choices=["sac", "ddpg"])
    p.add_argument("--replay", default="uniform", choices=["uniform", "per", "ntm"])
    p.add_argument("--lockstep", nargs="+", metavar="ALGO:REPLAY",
                   help="instead: these runs (e.g. sac:uniform ddpg:per), each alone and all in one program sharing the env step "
                        "(netm_jax.lockstep), at the first --fk")  # fmt: skip
    p.add_argument("--unroll", action="store_true",
                   help="unroll the IK's and the distance search's loops as on a GPU (netm_jax/envs/loops.py), on any backend: "
                        "a CPU's census of the GPU's program")  # fmt: skip
    p.add_argument("--hlo-dir", metavar="DIR",
                   help="also write each row's optimised HLO there (<label>.hlo.txt.gz): to compare two rows' fusions by hand")
    p.add_argument("--out", default="kernel_census.json")
    args = p.parse_args(argv)
    if args.unroll:
        os.environ["NETM_ENV_LOOPS"] = "unroll"  # envs/loops.py's override, read when the env is traced
    device = jax.devices()[0]
    rows = []
    if args.lockstep:
        runs = [tuple(r.split(":")) for r in args.lockstep]
        bad = [r for r in runs if len(r) != 2 or r[0] not in ("sac", "ddpg") or r[1] not in ("uniform", "per", "ntm")]
        if bad:
            p.error(f"--lockstep {' '.join(':'.join(b) for b in bad)}: expected ALGO:REPLAY, ALGO sac|ddpg, REPLAY uniform|per|ntm")
        configs = [census_config(args.agents, args.fk[0], args.dynamics, a, r) for a, r in runs]
        for a, r in runs:
            rows.append(row(f"{a}:{r} alone", chunk_hlo(args.agents, args.fk[0], args.dynamics, a, r)))
            print(f"{a}:{r} alone: {rows[-1]['total_per_step']:.0f} kernels a step", file=sys.stderr)
        alone = {k: sum(r["kernels_per_step"].get(k, 0.0) for r in rows) for k in set().union(*(r["kernels_per_step"] for r in rows))}
        rows.append({"label": "sum alone", "kernels_per_step": alone, "total_per_step": sum(alone.values()),
                     "loop_iterations_per_step": sum(r["loop_iterations_per_step"] for r in rows), "loops_without_trip_count": []})  # fmt: skip
        rows.append(row("one program, each run its own update", lockstep_hlo(configs, share=False)))
        rows.append(row("one program", lockstep_hlo(configs)))
        print(f"one program: {rows[-1]['total_per_step']:.0f} kernels a step (each run its own update: {rows[-2]['total_per_step']:.0f}; "
              f"alone, summed: {rows[-3]['total_per_step']:.0f})", file=sys.stderr)  # fmt: skip
    for fk in [] if args.lockstep else args.fk:
        for n in args.num_envs:
            label = f"fk={fk}" + (f", {n} envs" if args.num_envs != [1] else "")
            hlo, length = chunk_hlo(args.agents, fk, args.dynamics, args.algo, args.replay, n)
            rows.append({**row(label, (hlo, length)), "fk": fk, "num_envs": n})
            if args.hlo_dir:
                save_hlo(args.hlo_dir, label, hlo)
            print(f"{label}: {rows[-1]['total_per_step']:.0f} kernels a step", file=sys.stderr)
    meta = {"device": getattr(device, "device_kind", device.platform), "platform": device.platform, "jax": jax.__version__,
            "agents": args.agents, "num_envs": args.num_envs,
            "unrolled": loops.unrolled(), "dynamics": args.dynamics, "algo": args.algo, "replay": args.replay,
            "lockstep": args.lockstep, "fk": args.fk[0] if args.lockstep else None}  # fmt: skip
    with open(args.out, "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=2)
    parts = [p for p in PARTS + ("other",) if any(p in r["kernels_per_step"] for r in rows)]
    what = f"runs {', '.join(args.lockstep)}, fk={args.fk[0]}" if args.lockstep else f"{args.algo}, {args.replay}"
    print(f"# Kernels per training step on {meta['device']} ({what}, {args.dynamics}, {args.agents} agents a run)\n")
    print("| part | " + " | ".join(r["label"] for r in rows) + " |\n|---|" + "---|" * len(rows))
    for part in parts:
        print(f"| {part} | " + " | ".join(f"{r['kernels_per_step'].get(part, 0):.1f}" for r in rows) + " |")
    print("| **all** | " + " | ".join(f"**{r['total_per_step']:.1f}**" for r in rows) + " |")
    print("| loop iterations | " + " | ".join(f"{r['loop_iterations_per_step']:.2f}" for r in rows) + " |")
    print("| replay-sized copies in the program | " + " | ".join(str(r.get("replay_copies", "-")) for r in rows) + " |")


if __name__ == "__main__":
    main()
