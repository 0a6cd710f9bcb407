"""The paper's Table 2 grid as one lockstep program on one GPU: its wall-clock, compile included, and where it went.

    python benchmarks/table2_grid.py --legs precompile                        # GPU: the README's row (about 5 minutes)
    python benchmarks/table2_grid.py --legs plain                             # the same without the sibling compiles
    python benchmarks/table2_grid.py --legs precompile --dynamics physics     # the physics grid (about 11 minutes)

Each leg runs ``python -m experiments.table2 --preset paper --lockstep --checkpoint-every 1000`` (8 methods x 2
scenarios x 3 seeds x 1000 episodes, PER's alpha swept: 72 agents) into a fresh folder in a process of its own,
JAX's persistent compilation cache off, and reads its log: the set-up (run folders, NETM's demonstrations),
GAIL's pre-fill, the wait for the chunk program, the first chunk (compile included), the steady chunks'
pace, and the grid's wall-clock on its runs' clock. Legs: ``precompile`` compiles the programs in sibling
processes from the start (``netm_jax/precompile.py``); ``plain`` compiles each where it is first called.
Writes ``benchmarks/results/table2_grid/<card>.{md,json}``; a leg run again replaces its row, the other
legs' rows stay (each names its command and date). ``--keep DIR`` keeps the grid's run folders (their
checkpoints deleted) and its ``table2.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

from common import Results, add_results_arg

SETUP = re.compile(
    r"lockstep: setup ([\d.]+) s \(run folders: (.*?); learners and program ([\d.]+)\)(?:, GAIL pre-fill ([\d.]+) s)?$"
)
CHUNK = re.compile(r"lockstep: episode (\d+)/(\d+) \| ([\d,]+) steps/s \| (\d+) runs, (\d+) agents(.*)")
FIRST = re.compile(r"first chunk ([\d.]+) s")
CHUNK_PROGRAM = re.compile(r"^precompile: used \((.*)\)")  # the chunk program compiled in a sibling: its seconds
SIBLING = re.compile(r"^precompile \((.*?)\): used \((.*)\)")  # NETM's init or GAIL round compiled in a sibling
FOLDER_PARTS = re.compile(r"lockstep: run folder (\S+): (.*)$")  # a NETM folder's set-up by part
RUN_ROW = re.compile(r"\| `(\S+)` \| \d+ \| (\d+) s, one program of (\d+) runs")  # experiments.table2's table of runs
LEGS = {"precompile": ["--precompile"], "plain": []}


def _seconds(text: str) -> dict:
    return {k: float(v) for k, v in (p.split(" ") for p in text.split(", "))}


def parse(text: str, episode_length: int = 100) -> dict:
    """Where a lockstep grid's time went, from the lines ``lockstep_grid.train_lockstep`` and ``experiments.table2``
    print: set-up, pre-fill, the siblings' seconds, each chunk's pace, the wall-clock on the runs' clock."""
    out: dict = {"chunks": []}
    previous = total = 0
    for line in text.splitlines():
        line = line.strip()
        if m := SETUP.search(line):
            out["setup_s"] = float(m.group(1))
            out["run_folders_s"] = {name: float(s) for name, s in (p.rsplit(" ", 1) for p in m.group(2).split(", "))}
            out["learners_and_program_s"] = float(m.group(3))
            out["gail_prefill_s"] = float(m.group(4) or 0.0)
        elif m := FOLDER_PARTS.search(line):
            out.setdefault("run_folder_parts_s", {})[m.group(1)] = _seconds(m.group(2))
        elif m := CHUNK.search(line):
            episode, pace, agents = int(m.group(1)), float(m.group(3).replace(",", "")), int(m.group(5))
            chunk = {
                "episode": episode,
                "steps_per_s": pace,
                "s": round(agents * (episode - previous) * episode_length / pace, 2),
            }
            if f := FIRST.search(m.group(6)):
                chunk["first_chunk_s"] = float(f.group(1))
            out["chunks"].append(chunk)
            out["agents"], out["runs"], previous, total = agents, int(m.group(4)), episode, int(m.group(2))
        elif m := CHUNK_PROGRAM.search(line):
            out["chunk_program"] = _seconds(m.group(1))
        elif m := SIBLING.search(line):
            out.setdefault("siblings", {})[m.group(1)] = _seconds(m.group(2))
        elif m := RUN_ROW.search(line):
            out["wall_s"] = max(out.get("wall_s", 0.0), float(m.group(2)))
    if not out["chunks"]:
        raise ValueError("no 'lockstep: episode' lines: not a lockstep grid's log")
    first, rest = out["chunks"][0], out["chunks"][1:]
    out["first_chunk_s"] = first.get("first_chunk_s", first["s"])
    out["steady_s"] = round(sum(c["s"] for c in rest), 1)
    out["steady_median_steps_per_s"] = statistics.median(c["steps_per_s"] for c in rest) if rest else None
    out["complete"] = previous == total
    return out


def run_leg(leg: str, args) -> dict:
    """One leg's grid in a fresh process and folder; its parsed log, the process's wall-clock and its command."""
    folder = args.keep or tempfile.mkdtemp(prefix="table2_grid_")
    cmd = [
        sys.executable,
        "-m",
        "experiments.table2",
        "--preset",
        "paper",
        "--lockstep",
        "--checkpoint-every",
        "1000",
        "--dynamics",
        args.dynamics,
        "--fk",
        args.fk,
        "--out",
        folder,
        *LEGS[leg],
    ]
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}  # compile included: no cache
    t0 = time.perf_counter()
    proc = subprocess.run(
        cmd, env=env, capture_output=True, text=True, cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    )
    process_s = time.perf_counter() - t0
    log = proc.stdout + proc.stderr
    if args.log_dir:
        os.makedirs(args.log_dir, exist_ok=True)
        with open(os.path.join(args.log_dir, f"{leg}_{args.dynamics}.log"), "w") as f:
            f.write(log)
    for d in os.listdir(folder):  # the runs' checkpoints hold every replay: gigabytes, and the study keeps none
        shutil.rmtree(os.path.join(folder, d, "checkpoints"), ignore_errors=True)
    if not args.keep:
        shutil.rmtree(folder, ignore_errors=True)
    if proc.returncode != 0:
        raise SystemExit(
            f"table2_grid: leg {leg!r} exited with {proc.returncode}:\n" + "\n".join(log.splitlines()[-20:])
        )
    command = "python -m " + " ".join(cmd[2 : cmd.index("--out")] + cmd[cmd.index("--out") + 2 :])
    return {
        "leg": leg,
        "dynamics": args.dynamics,
        "fk": args.fk,
        "process_s": process_s,
        "grid_command": command,
        **parse(log),
    }


def table(rows: list) -> str:
    lines = [
        "| leg | dynamics | agents | wall-clock (the runs' clock) | set-up | of it NETM's folders | GAIL pre-fill | "
        "waited for the chunk program | first chunk (compile) | steady chunks | steady pace | date |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        netm = sum(s for n, s in r.get("run_folders_s", {}).items() if "netm" in n)
        waited = r.get("chunk_program", {}).get("waited_s")
        pace = r["steady_median_steps_per_s"]
        lines.append(
            f"| {r['leg']} | {r['dynamics']} | {r['agents']} | **{r.get('wall_s', r['process_s']):.0f} s** | "
            f"{r.get('setup_s', 0):.1f} s | {netm:.1f} s | {r.get('gail_prefill_s', 0):.1f} s | "
            f"{'-' if waited is None else f'{waited:.1f} s'} | {r['first_chunk_s']:.1f} s | {r['steady_s']:.1f} s | "
            f"{'-' if pace is None else f'{pace:,.0f} steps/s'} | {r['date']} |"
        )
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--legs", nargs="+", choices=list(LEGS), default=["precompile"])
    p.add_argument("--dynamics", choices=("kinematic", "physics"), default="kinematic")
    p.add_argument(
        "--fk", choices=("mjx", "kernel", "chain"), default="kernel", help="the env's IK kinematics (kernel: a GPU's)"
    )
    p.add_argument("--keep", default=None, metavar="DIR", help="run the grid into DIR and keep its runs (one leg only)")
    p.add_argument("--log-dir", default=None, metavar="DIR", help="keep each leg's log here")
    add_results_arg(p)
    args = p.parse_args(argv)
    if args.keep and len(args.legs) > 1:
        p.error("--keep holds one grid: give one leg")
    out = Results("table2_grid", args.results)
    rows = json.loads(out.json_path.read_text())["rows"] if out.json_path.is_file() else []
    for leg in args.legs:
        row = {
            **run_leg(leg, args),
            "command": out.meta["command"],
            "date": out.meta["date"],
            "commit": out.meta["commit"],
        }
        rows = [r for r in rows if (r["leg"], r["dynamics"]) != (leg, args.dynamics)] + [row]
        out.save({"rows": rows})
    out.write_md(
        "The Table 2 grid (8 methods x 2 scenarios x 3 seeds x 1000 episodes, PER's alpha swept: 72 agents) as one "
        "lockstep program, compile included, JAX's compilation cache off. Each row's command: its `grid_command` in "
        "the JSON.\n\n" + table(rows)
    )


if __name__ == "__main__":
    main()
