"""The learner's per-step call alone on the CPU: one transition into the replay and one SAC update
(the jitted, seed-vmapped, donated ``learn`` the CPU backend's loop calls every step past the warm-up,
``keep="always"``: "always"; the same with the program's own keep-after-warm-up select over the agent
state, as that loop called it until session 22: "select"; its ``store`` and ``update`` as two calls, as
that loop ran them at one seed until session 13: "two programs"; "always" with XLA's fusion emitters off,
as the process's flag has them and the learner was compiled until session 26: "no-emitters", jaxlib 0.10
only), without the environment or the host loop, so that the per-step breakdown in benchmarks/NOTES.md
has a command behind it.

    python benchmarks/cpu_update.py --out benchmarks/results/cpu_update.json

Settings as cpu_vs_sb3.py's: SAC 256x256, batch 64, replay 100,000, warm-up 0 (every call
updates). Prints a Markdown table and writes JSON. ``--ops`` adds where a call's time goes: a
profiler trace of the one-program call, XLA's thunks grouped by kind (matmuls, copies, selects,
the rest), each thunk's median time over the traced calls.

    python benchmarks/cpu_update.py --seeds 1 4 --ops --out /tmp/cpu_update_ops.json
    python benchmarks/cpu_update.py --seeds 1 8 --calls-of always no-emitters --out benchmarks/results/cpu_update_emitters.json
"""

from __future__ import annotations

import argparse
import collections
import functools
import glob
import gzip
import json
import os
import statistics
import tempfile
import time

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402  (before jax starts)

apply_cpu_flags()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from netm_jax import envs, runner, train_loops  # noqa: E402
from netm_jax.agents.base import Transition  # noqa: E402
from netm_jax.agents.config import AgentConfig  # noqa: E402
from netm_jax.replay import ReplayConfig  # noqa: E402
from netm_jax.sharding import vmap_seeds  # noqa: E402
from netm_jax.train import make_learner  # noqa: E402
from netm_jax.train_config import TrainConfig  # noqa: E402
from timing import cpu_machine  # noqa: E402  (benchmarks/timing.py)


def _two_programs(learner):
    v = lambda f: jax.jit(vmap_seeds(f, None), donate_argnums=0)  # noqa: E731  (as train_loops.learner_call wraps learn)
    store, update = v(learner.store), v(learner.update)

    def learn(ts, transitions, key):
        ts, guard = store(ts, transitions)
        return update(ts, guard, key)

    return learn


def _thunk_kind(name: str) -> str:
    """XLA CPU's thunk names: ``ynn_fusion`` (XNNPACK) and ``dot`` are the matmuls; ``copy`` a buffer copy;
    a fusion with ``select`` in its name is a jnp.where (the update's keep-after-warm-up select among them)."""
    if name.startswith(("ynn_fusion", "dot")):
        return "matmuls"
    if name.startswith("copy"):
        return "copies"
    if "select" in name:
        return "selects"
    if name.startswith("while"):
        return "while loops (threefry)"
    return "other thunks"


def op_profile(learn, ts, tr, keys, calls: int = 50):
    """Per-call time of each kind of thunk, from a jax.profiler trace: each thunk's median over the
    calls (this VM's stalls put single thunks at 10x their median), summed by kind. The sum is over
    thunks one after another; with two cores some run side by side, so it can exceed the call's time."""
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d, create_perfetto_trace=True):
            for _ in range(calls):
                ts, _ = learn(ts, tr, keys)
            jax.block_until_ready(ts)
        (path,) = glob.glob(f"{d}/**/*.trace.json.gz", recursive=True)
        events = json.load(gzip.open(path))
    events = events["traceEvents"] if isinstance(events, dict) else events
    per_thunk = collections.defaultdict(list)
    for e in events:  # XLA's own thunks; the executor, pjit and Python frames around them are left out
        if e.get("ph") == "X" and not e["name"].startswith(("ThunkExecutor", "Pjit", "$", "Common")):
            per_thunk[e["name"]].append(e["dur"] / 1e3)
    kinds = collections.defaultdict(lambda: [0.0, 0])
    for name, ms in per_thunk.items():
        k = kinds[_thunk_kind(name)]
        k[0] += statistics.median(ms) * len(ms) / calls
        k[1] += 1
    return ts, {kind: {"ms_per_call": v[0], "thunks": v[1]} for kind, v in sorted(kinds.items(), key=lambda kv: -kv[1][0])}


CALLS = {"always": "one program, keep=always", "select": "one program, keep=select", "split": "two programs (select)",
         "no-emitters": "one program, keep=always, XLA's fusion emitters off"}


def _without_emitters(learner):
    """The "always" call compiled as the process's ``--xla_cpu_use_fusion_emitters=false`` says, not with the
    emitters that ``train_loops.learner_call`` turns back on for it (``xla_flags.learner_compiler_options``)."""
    return jax.jit(vmap_seeds(functools.partial(learner.learn, keep="always"), None), donate_argnums=0,
                   compiler_options={"xla_cpu_use_fusion_emitters": False})


def time_learn(seeds: int, calls: int, capacity: int = 100_000, call: str = "always", ops: bool = False) -> dict:
    """call: one of CALLS: the one program the CPU loop calls past the warm-up ("always"), or, to
    compare, the same with its select ("select") or split into store and update (session 12's one-seed
    workaround, "split")."""
    cfg = TrainConfig(env=envs.make_config("static", "osr", "cpu"), agent=AgentConfig(algo="sac"),
                      replay=ReplayConfig(capacity=capacity), seeds=seeds, warmup_steps=0)  # fmt: skip
    learner = make_learner(cfg, cfg.env.observation_size, None)
    ts = runner.initial_state(cfg, None)
    # Warm-up 0 and every call's add before its update: every update is kept, so "always" is exact.
    one_program = train_loops.learner_call(learner, keep="select" if call == "select" else "always")  # also for XLA's FLOP count
    learn = _two_programs(learner) if call == "split" else _without_emitters(learner) if call == "no-emitters" else one_program
    obs = jnp.zeros((seeds, 1, cfg.env.observation_size))
    tr = Transition(obs, jnp.zeros((seeds, 1, 3)), jnp.zeros((seeds, 1)), obs, jnp.zeros((seeds, 1)))
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    for _ in range(3):  # compile and warm
        ts, info = learn(ts, tr, keys)
    jax.block_until_ready(ts)
    t0 = time.perf_counter()
    for _ in range(calls):
        ts, info = learn(ts, tr, keys)
    jax.block_until_ready(ts)
    ms = (time.perf_counter() - t0) / calls * 1e3
    # XLA's own count of the call's floating-point work: how far the update is from the CPU's arithmetic ceiling.
    cost = one_program.lower(ts, tr, keys).compile().cost_analysis()
    flops = float((cost[0] if isinstance(cost, (list, tuple)) else cost).get("flops", float("nan")))
    row = {"seeds": seeds, "capacity": capacity, "call": call, "programs": 2 if call == "split" else 1, "calls": calls, "ms_per_call": ms,
           "ms_per_agent_update": ms / seeds, "mflop_per_call": flops / 1e6, "gflop_per_s": flops / ms / 1e6}  # fmt: skip
    if ops and call in ("always", "select"):
        ts, row["ops"] = op_profile(one_program, ts, tr, keys)
    return row


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="*", default=[1, 4])
    p.add_argument("--calls", type=int, default=200)
    p.add_argument("--capacity", type=int, default=100_000, help="replay capacity (the call's time grows with it: benchmarks/NOTES.md)")
    p.add_argument("--calls-of", nargs="+", choices=list(CALLS), default=list(CALLS), metavar="CALL",
                   help=f"which learner calls to time, each seed count in turn: {', '.join(CALLS)}")
    p.add_argument("--ops", action="store_true", help="also profile the one-program calls: their time by kind of XLA thunk")
    p.add_argument("--out", default="cpu_update.json")
    args = p.parse_args(argv)
    rows = [time_learn(s, args.calls, args.capacity, c, args.ops) for s in args.seeds for c in args.calls_of]
    result = {"machine": cpu_machine(), "jax": jax.__version__,
              "xla_flags": os.environ.get("XLA_FLAGS", ""), "rows": rows}  # fmt: skip
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
    print(f"# The learner's per-step call on the CPU ({result['machine']}, jax {result['jax']})\n")
    print("| agents | learner call | ms per call | ms per agent's update | MFLOP per call (XLA) | GFLOP/s |\n|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['seeds']} | {CALLS[r['call']]} | {r['ms_per_call']:.2f} | {r['ms_per_agent_update']:.2f} | {r['mflop_per_call']:.0f} | {r['gflop_per_s']:.1f} |")
    profiled = [r for r in rows if "ops" in r]
    if profiled:
        print("\nWhere the one-program calls' time goes (profiler trace, each thunk's median, summed by kind):\n")
        print("| agents | learner call | kind of thunk | thunks | ms per call |\n|---|---|---|---|---|")
        for r in profiled:
            for kind, v in r["ops"].items():
                print(f"| {r['seeds']} | {CALLS[r['call']]} | {kind} | {v['thunks']} | {v['ms_per_call']:.3f} |")


if __name__ == "__main__":
    main()
