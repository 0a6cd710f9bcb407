"""Bring a study's complete runs from one ``--out`` folder into another: a lent machine's
unpacked tarball, or runs made on another machine, into the committed results.

    python -m experiments.merge /tmp/table2 experiments/results/table2/readings-default
    python -m experiments.table2 --no-run --out experiments/results/table2/readings-default   # then the table again

The results file is the one JSON file in SRC that holds a study's runs (``table2.json``, ``figures.json``,
...) unless ``--results`` names it. Runs already in DST are kept; checkpoints are not copied (see
:func:`experiments.study_results.merge`).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

from experiments import study_results


def results_file(src: pathlib.Path):
    """The name of the one JSON file in ``src`` that holds a study's runs, or None where there is none or several."""
    found = []
    for path in sorted(src.glob("*.json")):
        try:
            if isinstance(json.loads(path.read_text()).get("runs"), dict):
                found.append(path.name)
        except (ValueError, AttributeError, OSError):
            continue
    return found[0] if len(found) == 1 else None


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("src", type=pathlib.Path, help="the folder the runs were made in (holds the results file)")
    p.add_argument(
        "dst",
        type=pathlib.Path,
        help="the study's folder to merge them into, e.g. experiments/results/table2/readings-default",
    )
    p.add_argument("--results", help="the results file's name (default: the one in SRC)")
    args = p.parse_args(argv)
    name = args.results or results_file(args.src)
    if name is None:
        p.error(f"src: {args.src} holds no single study results file (name it with --results)")
    if not (args.src / name).is_file():
        p.error(f"src: {args.src / name} does not exist (name the results file with --results)")
    if not args.dst.is_dir():
        p.error(f"dst: {args.dst} is not a folder")
    try:
        merged = study_results.merge(args.src, args.dst, name)
    except FileNotFoundError as e:
        p.error(f"src: {e}")
    print(f"merged {len(merged)} runs into {args.dst / name}: {', '.join(merged) or 'none new'}", file=sys.stderr)


if __name__ == "__main__":
    main()
