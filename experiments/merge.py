"""Bring a study's complete runs from one ``--out`` folder into another: a device session's
unpacked tarball, or runs made on another machine, into the committed results.

    python -m experiments.merge /tmp/table2 experiments/results/table2
    python -m experiments.table2 --no-run     # then rewrite table2.md from the merged file

The results file is ``<DST folder name>.json`` unless ``--results`` says otherwise. Runs already in
DST are kept; checkpoints are not copied (see :func:`experiments.grid.merge`).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from experiments import grid


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("src", type=pathlib.Path, help="the folder the runs were made in (holds the results file)")
    p.add_argument("dst", type=pathlib.Path, help="the study's folder to merge them into, e.g. experiments/results/table2")
    p.add_argument("--results", help="the results file's name (default: DST's folder name + .json)")
    args = p.parse_args(argv)
    name = args.results or f"{args.dst.resolve().name}.json"
    if not (args.src / name).is_file():
        p.error(f"src: {args.src / name} does not exist (name the results file with --results)")
    if not args.dst.is_dir():
        p.error(f"dst: {args.dst} is not a folder")
    try:
        merged = grid.merge(args.src, args.dst, name)
    except FileNotFoundError as e:
        p.error(f"src: {e}")
    print(f"merged {len(merged)} runs into {args.dst / name}: {', '.join(merged) or 'none new'}", file=sys.stderr)


if __name__ == "__main__":
    main()
