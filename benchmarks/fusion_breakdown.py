"""One part's kernels per training step, by kind of kernel, from optimised HLO that
``kernel_census.py --hlo-dir`` saved: which kernels a part gains or loses between two programs
(issue 7's num_envs lead: the IK's 137 kernels a step at 1 env against 158 at 256, H200).

    python benchmarks/fusion_breakdown.py benchmarks/results/hlo_h200/fk_mjx_1_envs.hlo.txt.gz \\
        benchmarks/results/hlo_h200/fk_mjx_256_envs.hlo.txt.gz --part ik --out benchmarks/results/fusion_breakdown_ik_h200.json

A kernel's kind is XLA's fusion kind and the stem of its name (``loop_pad_fusion.12`` ->
kLoop, loop_pad_fusion: XLA names a fusion after its root's opcode), counted as
``kernel_census.census`` counts kernels (each loop iteration's, over the episode's steps).
Prints a Markdown table and writes JSON. No jax: it reads text.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import re

from kernel_census import census, part_of

EPISODE_LENGTH = 100  # the census programs' episode (envs.make_config's default): kernels per step = per episode / 100


def kind(line: str) -> str:
    name = re.match(r"\s*(?:ROOT\s+)?%?([\w\.\-]+)", line).group(1)
    fusion = re.search(r"kind=(k\w+)", line)
    return f"{fusion.group(1) if fusion else '-'} {re.sub(r'[.0-9]+$', '', name)}"


def breakdown(hlo: str, part: str) -> dict:
    counts = census(hlo, key=lambda line: kind(line) if part_of(line) == part else None)["kernels"]
    return {k: v / EPISODE_LENGTH for k, v in counts.items()}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("hlo", nargs="+", help="saved HLO files (.hlo.txt or .hlo.txt.gz)")
    p.add_argument("--part", default="ik", help="a kernel_census part (ik, frames, distances, ...)")
    p.add_argument("--out", default="fusion_breakdown.json")
    args = p.parse_args(argv)
    cols = {}
    for path in args.hlo:
        if not os.path.isfile(path):
            p.error(f"hlo: {path} is not a file (kernel_census.py --hlo-dir writes them)")
        with (gzip.open(path, "rt") if path.endswith(".gz") else open(path)) as f:
            cols[os.path.basename(path).split(".hlo")[0]] = breakdown(f.read(), args.part)
    with open(args.out, "w") as f:
        json.dump({"part": args.part, "per_step": cols}, f, indent=2)
    kinds = sorted(set().union(*cols.values()))
    print(f"# The {args.part} part's kernels per step, by kind\n")
    print("| kind | " + " | ".join(cols) + " |\n|---|" + "---|" * len(cols))
    for k in kinds:
        print(f"| {k} | " + " | ".join(f"{c.get(k, 0):.0f}" for c in cols.values()) + " |")
    print("| **all** | " + " | ".join(f"**{sum(c.values()):.0f}**" for c in cols.values()) + " |")


if __name__ == "__main__":
    main()
