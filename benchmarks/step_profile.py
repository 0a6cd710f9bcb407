"""Where an environment step's time goes on the device: a ``jax.profiler`` trace of env_throughput's
program, read back kernel by kernel.

    python benchmarks/step_profile.py --batch 48 --dynamics kinematic physics --fk mjx kernel   # GPU
    python benchmarks/step_profile.py --batch 4 --steps 3 --fk chain --results /tmp/sp          # CPU: XLA's CPU thunks

For each ``--fk`` it compiles ``env_throughput.env_rollout`` (``--steps`` env steps of ``vmap(env.step)`` in
one jitted scan), times it as env_throughput does (a warm-up, then the median of at least ``--repeats``
calls and ``--min-time`` seconds), then traces ``--traced`` more
calls and reads the trace's device events (a GPU's kernels, from its ``Stream`` lines; on CPU the
thunks XLA's runtime runs). Per env step it reports the wall time (untraced), the traced span (first
kernel's start to last kernel's end, over the traced calls' steps), the time some kernel was running
in it (busy: the union of the kernels' intervals), the rest (idle: launch latency and the gaps
between kernels, what a latency-bound step loses), the kernels launched, and that time by part of the step
(:func:`part_of` on each kernel's instruction in the compiled HLO: the ``jax.named_scope`` labels of
``envs/mjx_env.py``, ``envs/task.py`` and ``train.py``). The kernels that take the most time are listed by
name. Writes ``benchmarks/results/step_profile/<card>.{md,json}``; ``--keep-traces DIR`` keeps each trace
(``<dynamics>_<fk>_<batch>.trace.json.gz``, for ui.perfetto.dev) with the compiled HLO it ran.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import re
import shutil
import sys
import tempfile

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

import jax
import numpy as np

from common import Results, add_results_arg, time_calls
from env_throughput import env_rollout
from netm_jax.envs.config import FK


# Most specific first: a label's kernels are those whose op_name path holds it.
PARTS = (
    "ik",
    "physics",
    "frames",
    "motion",
    "distances",
    "task",
    "agent_act",
    "replay_add",
    "replay_sample",
    "agent_update",
    "replay_after_update",
)
NOT_KERNELS = {
    "parameter",
    "constant",
    "get-tuple-element",
    "tuple",
    "bitcast",
    "while",
    "conditional",
    "call",
    "after-all",
    "add-dependency",
    "opt-barrier",
    "partition-id",
    "replica-id",
}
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
    """ "vmap(jit(ik))" -> "ik": a name-stack segment without the transformations around it."""
    while re.fullmatch(r"[\w\-]+\((.*)\)", segment):
        segment = re.fullmatch(r"[\w\-]+\((.*)\)", segment).group(1)
    return segment


def part_of(line: str) -> str:
    m = re.search(r'op_name="([^"]+)"', line)
    segments = {_bare(s) for s in m.group(1).split("/")} if m else set()
    return next((p for p in PARTS if p in segments), "other")


def _names(trace: dict, what: str) -> dict:
    """pid (process_name) or (pid, tid) (thread_name) -> name, from a trace's metadata events."""
    out = {}
    for e in trace["traceEvents"]:
        if e.get("ph") == "M" and e.get("name") == what:
            out[e["pid"] if what == "process_name" else (e["pid"], e.get("tid"))] = e["args"]["name"]
    return out


def device_events(trace: dict) -> tuple[list[dict], str]:
    """The events that are device work, and where they came from. On a GPU: the complete ("X") events
    of the ``/device:GPU`` processes' ``Stream`` threads (the same process also holds derived lines,
    "XLA Ops" and "XLA Modules", that would count each kernel twice). Without a GPU process: the
    events that name an HLO op (``args.hlo_op``: the thunks of XLA's CPU runtime)."""
    procs, threads = _names(trace, "process_name"), _names(trace, "thread_name")
    gpu = {pid for pid, name in procs.items() if name.startswith("/device:GPU")}
    events = [e for e in trace["traceEvents"] if e.get("ph") == "X" and "dur" in e]
    if gpu:
        on_gpu = [e for e in events if e["pid"] in gpu]
        streams = [e for e in on_gpu if threads.get((e["pid"], e.get("tid")), "").startswith("Stream")]
        return (streams, "gpu streams") if streams else (on_gpu, "gpu process")
    return [e for e in events if "hlo_op" in e.get("args", {})], "hlo ops"


def busy_us(events: list[dict]) -> float:
    """Microseconds during which at least one event ran: the union of their intervals."""
    total, end = 0.0, -float("inf")
    for start, stop in sorted((e["ts"], e["ts"] + e["dur"]) for e in events):
        if start > end:
            total += stop - start
            end = stop
        elif stop > end:
            total += stop - end
            end = stop
    return total


def op_name(e: dict) -> str:
    """The HLO instruction an event ran. Inside a command buffer (a CUDA graph XLA records for a run of
    kernels) ``hlo_op`` names the buffer, and the event's name is the kernel's: the fusion's HLO name
    with ``.`` written ``_`` (``loop_add_fusion.4`` -> ``loop_add_fusion_4``), which is how
    ``parts_of_ops`` keys it too."""
    op = e.get("args", {}).get("hlo_op")
    return e["name"] if not op or op.startswith("command_buffer") else op


def parts_of_ops(hlo: str) -> dict:
    """HLO instruction name -> part of the step (:data:`PARTS`, or "other"); None for the
    instructions that only hold others (while, conditional, call: on CPU the trace times them around
    their bodies' thunks, which would count those twice)."""
    comps, _ = computations(hlo)
    out = {}
    for lines in comps.values():
        for line in lines:
            m = re.match(r"(?:ROOT\s+)?%?([\w\.\-]+)\s*=", line)
            if m:
                op = _OPCODE.search(line)
                out[m.group(1)] = out[m.group(1).replace(".", "_")] = (
                    None if op and op.group(1) in NOT_KERNELS else part_of(line)
                )
                for kernel in re.findall(r'\bname\\?"?\s*[:=]\s*\\?"(\w+)', line):  # a Triton call's kernel (netm_ik)
                    out.setdefault(kernel, part_of(line))
    return out


def summarise(events: list[dict], steps: int, parts: dict, top: int = 12) -> dict:
    """Per env step: the traced span, busy time, idle (span - busy), kernels, time by part; and the ``top``
    kernels by time."""
    named = [(op_name(e), e) for e in events]
    named = [(op, e) for op, e in named if parts.get(op, "unmatched") is not None]
    events = [e for _, e in named]
    by_op, count, by_part = collections.Counter(), collections.Counter(), collections.Counter()
    for op, e in named:
        by_op[op] += e["dur"]
        count[op] += 1
        by_part[parts.get(op, "unmatched")] += e["dur"]
    span = max(e["ts"] + e["dur"] for e in events) - min(e["ts"] for e in events)
    busy = busy_us(events)
    return {
        "traced_us_per_step": span / steps,
        "busy_us_per_step": busy / steps,
        "idle_us_per_step": (span - busy) / steps,
        "kernel_us_per_step": sum(by_op.values()) / steps,
        "kernels_per_step": len(events) / steps,
        "us_per_step_by_part": {k: v / steps for k, v in by_part.most_common()},
        "top_kernels": [
            {
                "op": op,
                "part": parts.get(op, "unmatched"),
                "us_per_step": t / steps,
                "launches_per_step": count[op] / steps,
                "mean_us": t / count[op],
            }
            for op, t in by_op.most_common(top)
        ],
    }


def load_trace(folder: str) -> tuple[dict, str]:
    """The newest perfetto trace jax.profiler wrote under ``folder``, and its path."""
    paths = glob.glob(os.path.join(folder, "plugins", "profile", "*", "perfetto_trace.json.gz"))
    if not paths:
        raise FileNotFoundError(f"no perfetto_trace.json.gz under {folder}/plugins/profile: did the trace run?")
    path = max(paths, key=os.path.getmtime)
    with gzip.open(path, "rt") as f:
        return json.load(f), path


def profile(
    dynamics: str, batch: int, steps: int, fk: str, repeats: int, traced: int, keep: str | None, min_time: float = 0.0
) -> dict:
    env, run, state, actions = env_rollout(dynamics, batch, steps, fk)
    walls = []  # timed as env_throughput times it (jit's C++ dispatch, a warm-up, then the calls)
    compile_s, _, _ = time_calls(run, state, actions, repeats=repeats, min_time=min_time, runs=walls)
    hlo = run.lower(state, actions).compile().as_text()  # the same program (from the compilation cache where on)
    folder = tempfile.mkdtemp(prefix="step_profile_")
    with jax.profiler.trace(folder, create_perfetto_trace=True):
        for _ in range(traced):
            jax.block_until_ready(run(state, actions))
    trace, path = load_trace(folder)
    if keep:
        shutil.copy(path, keep)
        with gzip.open(keep.replace(".trace.json.gz", ".hlo.txt.gz"), "wt") as f:  # the parts, re-readable offline
            f.write(hlo)
    shutil.rmtree(folder, ignore_errors=True)
    events, source = device_events(trace)
    if not events:
        raise RuntimeError(
            f"the trace holds no device events (processes: {sorted(_names(trace, 'process_name').values())})"
        )
    s = summarise(events, traced * steps, parts_of_ops(hlo))
    wall_us = float(np.median(walls)) / steps * 1e6
    return {
        "dynamics": dynamics,
        "batch": batch,
        "fk": fk,
        "n_substeps": env.n_substeps,
        "compile_s": compile_s,
        "wall_us_per_step": wall_us,
        "wall_min_us_per_step": min(walls) / steps * 1e6,
        "events_from": source,
        "trace": keep,
        **s,
    }


def markdown(steps: int, traced: int, rows: list[dict]) -> str:
    out = [
        f"{steps} env steps a scan, {traced} traced calls.",
        "",
        "| dynamics | fk | batch | wall (us/step) | traced (us/step) | busy | idle | kernels/step | busy us by part |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        parts = ", ".join(f"{k} {v:.1f}" for k, v in r["us_per_step_by_part"].items())
        out.append(
            f"| {r['dynamics']} | {r['fk']} | {r['batch']} | {r['wall_us_per_step']:.1f} | "
            f"{r['traced_us_per_step']:.1f} | "
            f"{r['busy_us_per_step']:.1f} | {r['idle_us_per_step']:.1f} | {r['kernels_per_step']:.1f} | {parts} |"
        )
    for r in rows:
        out += [
            f"\nTop kernels, {r['dynamics']} fk={r['fk']} batch {r['batch']}:\n",
            "| kernel | part | us/step | launches/step | mean us |",
            "|---|---|---|---|---|",
        ]
        out += [
            f"| `{k['op']}` | {k['part']} | {k['us_per_step']:.2f} | {k['launches_per_step']:.1f} | "
            f"{k['mean_us']:.2f} |"
            for k in r["top_kernels"]
        ]
    return "\n".join(out)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, nargs="+", default=[48])
    p.add_argument("--steps", type=int, default=100, help="env steps per scan (one call), as env_throughput")
    p.add_argument("--repeats", type=int, default=5, help="timed calls before the trace, at least")
    p.add_argument("--min-time", type=float, default=0.5, help="seconds of timed calls, at least")
    p.add_argument("--traced", type=int, default=3, help="calls inside the trace")
    p.add_argument("--fk", nargs="+", default=["mjx", "kernel"], choices=list(FK))
    p.add_argument("--dynamics", nargs="+", default=["kinematic"], choices=["physics", "kinematic"])
    p.add_argument("--keep-traces", default=None, metavar="DIR", help="keep each trace and its HLO in this folder")
    add_results_arg(p)
    args = p.parse_args(argv)
    for name in ("steps", "repeats", "traced"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be at least 1, got {getattr(args, name)}")
    if min(args.batch) < 1:
        p.error(f"--batch must be at least 1, got {min(args.batch)}")
    out = Results("step_profile", args.results)
    if args.keep_traces:
        os.makedirs(args.keep_traces, exist_ok=True)
    rows = []
    for dyn in args.dynamics:
        for batch in args.batch:
            for fk in args.fk:
                keep = os.path.join(args.keep_traces, f"{dyn}_{fk}_{batch}.trace.json.gz") if args.keep_traces else None
                r = profile(dyn, batch, args.steps, fk, args.repeats, args.traced, keep, args.min_time)
                rows.append(r)
                out.save({"steps": args.steps, "traced": args.traced, "rows": rows})
                print(
                    f"{dyn} fk={fk} batch {batch}: wall {r['wall_us_per_step']:.1f} us/step, busy "
                    f"{r['busy_us_per_step']:.1f}, {r['kernels_per_step']:.1f} kernels/step",
                    file=sys.stderr,
                )
    out.write_md(markdown(args.steps, args.traced, rows))


if __name__ == "__main__":
    main()
