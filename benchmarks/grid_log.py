"""Where a lockstep grid's time went, read from its logs (``gpu_session.sh grid``'s ``<name>-<word>.log``).

    python benchmarks/grid_log.py table2_lockstep_phi005-ddpg.log table2_lockstep_phi005-sac.log --out grid.json

Prints one row a program: its set-up (the run folders' own seconds), NETM's GAIL pre-fill, the first chunk (compile
included), the steady chunks (their seconds summed, and their median pace) and the program's whole wall-clock on its
runs' clock, as ``runner.train_lockstep`` and ``experiments.table2`` print them; the JSON also holds a program compiled
ahead's seconds (``precompile`` / ``compile_ahead``: its lower, compile, wait and load seconds) where the log has them,
and NETM's init and GAIL round compiled in siblings (``precompiled``: by program). The wait for the precompiled chunk
program comes between the set-up line and the first chunk and is in neither. A chunk's seconds are its steps (the
program's agents x the chunk's episodes x the episode length) over its printed pace.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from pathlib import Path

SETUP = re.compile(r"lockstep: setup ([\d.]+) s \(run folders: (.*?); learners and program ([\d.]+)\), GAIL pre-fill ([\d.]+) s")
SETUP_NO_GAIL = re.compile(r"lockstep: setup ([\d.]+) s \(run folders: (.*?); learners and program ([\d.]+)\)$")
CHUNK = re.compile(r"lockstep: episode (\d+)/(\d+) \| ([\d,]+) steps/s \| (\d+) runs, (\d+) agents(.*)")
FIRST = re.compile(r"first chunk ([\d.]+) s")
AHEAD = re.compile(r"(precompile|compile-ahead): used \((.*)\)")  # the program compiled ahead: its seconds
SIBLING = re.compile(r"precompile \((.*?)\): used \((.*)\)")  # NETM's init or GAIL round compiled in a sibling
HEADER = re.compile(r"lockstep: \d+ runs in one program: (.*)")
FOLDER_PARTS = re.compile(r"lockstep: run folder (\S+): (.*)$")  # a NETM folder's set-up by part (since session 42)
RUN_ROW = re.compile(r"\| `(\S+)` \| \d+ \| (\d+) s, one program")  # experiments.table2's table of runs


def _seconds(text: str) -> dict:
    return {k: float(v) for k, v in (p.split(" ") for p in text.split(", "))}


def parse(text: str, episode_length: int = 100) -> dict:
    out: dict = {"chunks": []}
    previous = 0
    for line in text.splitlines():
        line = line.strip()
        if m := SETUP.search(line) or SETUP_NO_GAIL.search(line):
            out["setup_s"] = float(m.group(1))
            out["run_folders_s"] = {name: float(s) for name, s in (p.rsplit(" ", 1) for p in m.group(2).split(", "))}
            out["learners_and_program_s"] = float(m.group(3))
            out["gail_prefill_s"] = float(m.group(4)) if m.re is SETUP else 0.0
        elif m := FOLDER_PARTS.search(line):
            out.setdefault("run_folder_parts_s", {})[m.group(1)] = _seconds(m.group(2))
        elif m := CHUNK.search(line):
            episode, pace, agents = int(m.group(1)), float(m.group(3).replace(",", "")), int(m.group(5))
            steps = agents * (episode - previous) * episode_length
            chunk = {"episode": episode, "steps_per_s": pace, "s": round(steps / pace, 2)}
            if f := FIRST.search(m.group(6)):
                chunk["first_chunk_s"] = float(f.group(1))
            out["chunks"].append(chunk)
            out["agents"], out["runs"], previous, total = agents, int(m.group(4)), episode, int(m.group(2))
        elif m := AHEAD.search(line):
            out[m.group(1).replace("-", "_")] = _seconds(m.group(2))
        elif m := SIBLING.search(line):
            out.setdefault("precompiled", {})[m.group(1)] = _seconds(m.group(2))
        elif m := HEADER.search(line):
            out["run_names"] = m.group(1).split(", ")
        elif (m := RUN_ROW.search(line)) and m.group(1) in out.get("run_names", ()):
            out["wall_s"] = max(out.get("wall_s", 0.0), float(m.group(2)))
    if not out["chunks"]:
        raise ValueError("no 'lockstep: episode' lines: not a lockstep grid's log")
    first, rest = out["chunks"][0], out["chunks"][1:]
    out["first_chunk_s"] = first.get("first_chunk_s", first["s"])
    out["steady_s"] = round(sum(c["s"] for c in rest), 1)
    out["steady_median_steps_per_s"] = statistics.median(c["steps_per_s"] for c in rest) if rest else None
    out["complete"] = previous == total
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("logs", nargs="+", type=Path, help="one lockstep program's log each")
    p.add_argument("--episode-length", type=int, default=100)
    p.add_argument("--out", type=Path, help="JSON file to write (one entry a log, by its file name)")
    args = p.parse_args(argv)
    rows = {}
    for log in args.logs:
        if not log.is_file():
            p.error(f"logs: {log} is not a file")
        try:
            rows[log.name] = parse(log.read_text(), args.episode_length)
        except ValueError as err:
            p.error(f"logs: {log}: {err}")
    print("| log | agents | set-up | of it NETM's folder | GAIL pre-fill | waited for the precompiled program | first chunk (compile) | "
          "steady chunks | steady pace | wall-clock | complete |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        netm = max((s for n, s in r.get("run_folders_s", {}).items() if "netm" in n), default=None)
        seconds = lambda x, f=".1f": "-" if x is None else f"{x:{f}} s"  # noqa: E731  (older logs lack the set-up line)
        pace = r["steady_median_steps_per_s"]
        waited = r.get("precompile", {}).get("waited_s")
        print(f"| {name} | {r['agents']} | {seconds(r.get('setup_s'))} | {seconds(netm)} | {seconds(r.get('gail_prefill_s'))} "
              f"| {seconds(waited)} | {seconds(r['first_chunk_s'])} | {seconds(r['steady_s'])} | {pace:,.0f} steps/s | {seconds(r.get('wall_s'), '.0f')} "
              f"| {'yes' if r['complete'] else 'no'} |")  # fmt: skip
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1) + "\n")
        print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
