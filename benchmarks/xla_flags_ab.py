"""One benchmark under several sets of XLA flags, each in a fresh process, in one call: a same-run A/B of flags.

    python benchmarks/xla_flags_ab.py --metric lockstep.ms_per_step --lower-is-better \\
        --leg default= \\
        --leg no-graphs=--xla_gpu_enable_command_buffer= \\
        --leg graphs-loops=--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL \\
        --out $OUT/flags_ab.json -- benchmarks/lockstep_throughput.py --runs sac:uniform sac:per sac:ntm --skip-alone --episodes 5

Each leg runs ``python <script> <its arguments> --out <a file of its own>`` with ``XLA_FLAGS`` set to the
environment's flags followed by the leg's own (a leg's ``VAR=value`` words set environment variables instead:
``--leg kept=NETM_ENV_LOOPS=keep --xla_gpu_enable_command_buffer=...`` keeps the environment's loops, envs/loops.py), and JAX's persistent compilation cache off (a program compiled under
other flags must not be read back). ``--metric`` is a dotted path into the script's JSON (``lockstep.ms_per_step``,
``rows.0.steps_per_s``), repeatable (one leg then gives a step time and a compile time, in the same process);
each leg's values are printed beside the first leg's as ratios, the first metric deciding ``value``. The legs run one after another,
in the order given, so the machine is the same; repeat the first leg last (``--leg default-again=``) to see the drift.
Every script under ``benchmarks/`` that takes ``--out`` works. Prints a Markdown table and writes JSON (after each leg:
a cut call keeps the legs it finished).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time


ENV_ASSIGNMENT = re.compile(r"^[A-Z_][A-Z0-9_]*=")  # a leg's VAR=value: an environment variable, not an XLA flag


def parse_leg(text: str):
    name, sep, flags = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"--leg {text!r}: expected NAME=FLAGS (FLAGS may be empty: 'default=')")
    bad = [t for t in flags.split() if not t.startswith("-") and not ENV_ASSIGNMENT.match(t)]
    if bad:
        raise argparse.ArgumentTypeError(f"--leg {text!r}: {' '.join(bad)} is neither an XLA flag (--name=value) nor VAR=value")
    return name, flags.strip()


def split_flags(flags: str):
    """(XLA flags, environment variables) of a leg's FLAGS."""
    tokens = flags.split()
    env = dict(t.split("=", 1) for t in tokens if ENV_ASSIGNMENT.match(t))
    return " ".join(t for t in tokens if not ENV_ASSIGNMENT.match(t)), env


def dig(tree, path: str):
    """``tree``'s value at the dotted ``path`` (list indices as numbers)."""
    node = tree
    for part in path.split("."):
        try:
            node = node[int(part)] if isinstance(node, list) else node[part]
        except (KeyError, IndexError, ValueError, TypeError):
            raise KeyError(f"--metric {path!r}: no {part!r} in the script's JSON (keys there: "
                           f"{list(node) if isinstance(node, dict) else type(node).__name__})") from None  # fmt: skip
    if not isinstance(node, (int, float)):
        raise KeyError(f"--metric {path!r} is a {type(node).__name__}, not a number")
    return float(node)


def run_leg(script: str, args, flags: str, metrics) -> dict:
    xla, variables = split_flags(flags)
    env = {**os.environ, **variables}
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + xla).strip()
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env["JAX_ENABLE_COMPILATION_CACHE"] = "false"
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "leg.json")
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, script, *args, "--out", out], env=env, stdout=subprocess.PIPE, text=True)
        wall = time.perf_counter() - t0
        if done.returncode != 0 or not os.path.isfile(out):
            return {"flags": flags, "error": f"exited with {done.returncode}", "wall_s": wall}
        with open(out) as f:
            result = json.load(f)
    values = {m: dig(result, m) for m in metrics}
    return {"flags": flags, "value": values[metrics[0]], "values": values, "wall_s": wall, "stdout": done.stdout[-2000:]}


def table(meta: dict, rows: list) -> str:
    better = "lower" if meta["lower_is_better"] else "higher"
    metrics = meta["metrics"]
    lines = [f"# `{meta['script']}` under several XLA flags ({', '.join(metrics)}; {better} is better)\n",
             "| leg | XLA flags added | " + " | ".join(f"{m} | over the first leg" for m in metrics) + " | leg's wall-clock |",
             "|---|---|" + "---|---|" * len(metrics) + "---|"]  # fmt: skip
    first = next((r["values"] for r in rows if "values" in r), None)
    for r in rows:
        if "values" not in r:
            lines.append(f"| {r['leg']} | {r['flags'] or '-'} | {r['error']} |" + " - |" * (2 * len(metrics) - 1) + f" {r['wall_s']:.0f} s |")
            continue
        cells = []
        for m in metrics:
            v, b = r["values"][m], first[m]
            gain = (b / v if meta["lower_is_better"] else v / b) if b and v else float("nan")
            cells.append(f"{v:.4g} | {gain:.2f}x")
        lines.append(f"| {r['leg']} | {r['flags'] or '-'} | " + " | ".join(cells) + f" | {r['wall_s']:.0f} s |")
    return "\n".join(lines)


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--" not in argv:
        raise SystemExit("usage: xla_flags_ab.py --metric PATH --leg NAME=FLAGS [--leg ...] [--out F] -- SCRIPT [ARGS]")
    cut = argv.index("--")
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--leg", type=parse_leg, action="append", required=True, metavar="NAME=FLAGS")
    p.add_argument("--metric", action="append", required=True, help="dotted path into the script's JSON, e.g. lockstep.ms_per_step (repeatable)")
    p.add_argument("--lower-is-better", action="store_true", help="the metric is a time, not a rate")
    p.add_argument("--out", default="xla_flags_ab.json")
    args = p.parse_args(argv[:cut])
    script, script_args = (argv[cut + 1:] or [None])[0], argv[cut + 2:]
    if script is None or not os.path.isfile(script):
        p.error(f"the script after '--' ({script!r}) is not a file")
    if "--out" in script_args:
        p.error("the script's --out is set by each leg; leave it out after '--'")
    names = [n for n, _ in args.leg]
    if len(set(names)) != len(names):
        p.error(f"--leg names must differ: {names}")
    meta = {"script": " ".join([script, *script_args]), "metric": args.metric[0], "metrics": args.metric, "lower_is_better": args.lower_is_better,
            "base_xla_flags": os.environ.get("XLA_FLAGS", "")}  # fmt: skip
    rows = []
    for name, flags in args.leg:
        try:
            rows.append({"leg": name, **run_leg(script, script_args, flags, args.metric)})
        except KeyError as err:
            p.error(str(err.args[0]))
        print(f"{name}: {rows[-1].get('value', rows[-1].get('error'))}", file=sys.stderr)
        with open(args.out, "w") as f:
            json.dump({"meta": meta, "rows": rows}, f, indent=2)
    print(table(meta, rows))


if __name__ == "__main__":
    main()
