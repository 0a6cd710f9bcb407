"""Does compiling the lockstep program during NETM's pre-fill pay? The time from the start of
``runner.train_lockstep`` to the end of its first chunk, for Table 2's runs, with the program
compiled ahead in a thread during the pre-fill (netm_jax/compile_ahead.py), compiled at its
first call after it, (GPU) ahead with XLA's autotuning off, the compile's suspected bulk, and
compiled in a sibling process from the start (``precompile``, netm_jax/precompile.py).

    python benchmarks/compile_ahead_ab.py --preset paper --out $OUT/compile_ahead_ab.json   # GPU
    python benchmarks/compile_ahead_ab.py --preset smoke-mjx --legs sequential ahead        # CPU, a few minutes
    python benchmarks/compile_ahead_ab.py --legs sequential precompile --out $OUT/precompile_ab.json  # GPU, the sibling process
    python benchmarks/compile_ahead_ab.py --render compile_ahead_ab.json                    # the table of a cut call's legs

Each leg runs in a fresh subprocess (no program cached in memory) with JAX's persistent
compilation cache off, the runs in a fresh temporary folder. A leg's figures: its wall time to
the first chunk's end (setup, pre-fill, compile, one chunk and its checkpoint), the pre-fill's
own wall time (gail_prefill.json) and, ahead, the thread's lower and compile seconds and how long
the first call waited for it. Prints a Markdown table and writes JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time

# leg -> (where the program compiles ahead: "" not at all, "thread" netm_jax.compile_ahead, "process" netm_jax.precompile; XLA flags)
LEGS = {"sequential": ("", ""), "ahead": ("thread", ""), "ahead-no-autotune": ("thread", "--xla_gpu_autotune_level=0"),
        "precompile": ("process", "")}


def configs(preset: str, only=None):
    """(name, TrainConfig) of Table 2's runs under ``preset`` whose names are in ``only`` (all: None)."""
    from experiments import grid, table2

    if preset == "smoke-mjx":  # the smoke grid on the MJX backend (lockstep's), for a CPU check
        p, alphas = dataclasses.replace(grid.PRESETS["smoke"], backend="mjx"), table2.ALPHAS["smoke"]
    else:
        p, alphas = grid.PRESETS[preset], table2.ALPHAS[preset]
    return [(n, c) for n, _, c in table2.runs(p, alphas) if only is None or n in only]


def one_leg(preset: str, only, ahead: str, folder: str) -> dict:
    """In this process: the runs in one lockstep program, stopped after the first chunk."""
    from netm_jax.xla_flags import apply_cpu_flags

    apply_cpu_flags()
    import jax

    jax.config.update("jax_enable_compilation_cache", False)
    from netm_jax import runner

    named = configs(preset, only)
    dirs = [os.path.join(folder, n) for n, _ in named]
    t0 = time.perf_counter()
    lines = []
    real = runner._stderr
    runner._stderr = lambda line: (lines.append(line), real(line))  # the compile-ahead's lines (used or not, fallbacks), kept
    runner.train_lockstep([c for _, c in named], dirs, [False] * len(named), overwrite=True, stop_after=1,
                          compile_ahead=ahead == "thread", precompile=ahead == "process")  # fmt: skip
    wall = time.perf_counter() - t0
    prefill = [json.load(open(os.path.join(d, "gail_prefill.json")))["wall_s_incl_compile"] for d in dirs
               if os.path.exists(os.path.join(d, "gail_prefill.json"))]  # fmt: skip
    return {"wall_to_first_chunk_s": wall, "prefill_s": sum(prefill), "compile_ahead": "; ".join(lines) or None,
            "device": jax.devices()[0].device_kind, "jax": jax.__version__}  # fmt: skip


def table(meta: dict, rows: list) -> str:
    out = [f"# Lockstep program compiled ahead or not, on {meta['device']} ({meta['preset']}: {', '.join(meta['runs'])})\n",
           "| leg | XLA flags | wall to first chunk's end (s) | pre-fill (s) | compile-ahead |", "|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        out.append(f"| {r['leg']} | {r['xla_flags'] or '-'} | {r['wall_to_first_chunk_s']:.1f} | {r['prefill_s']:.1f} | {r['compile_ahead'] or '-'} |")
    return "\n".join(out)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="paper", choices=["paper", "smoke-mjx"])
    p.add_argument("--only", nargs="+", default=["sac-uniform-osr-both", "sac-netm-osr-both"],
                   help="Table 2's runs in the program (default: one with a pre-fill and one without; the grid's SAC program has 4)")
    p.add_argument("--legs", nargs="+", default=list(LEGS), choices=list(LEGS))
    p.add_argument("--out", default="compile_ahead_ab.json")
    p.add_argument("--render", metavar="JSON", help="print the table of a JSON this script wrote (a cut call's legs) and exit")
    p.add_argument("--child", choices=list(LEGS), help=argparse.SUPPRESS)
    p.add_argument("--dir", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.render:
        with open(args.render) as f:
            print(table(**json.load(f)))
        return
    if args.child:
        print(json.dumps(one_leg(args.preset, args.only, LEGS[args.child][0], args.dir)))
        return
    names = [n for n, _ in configs(args.preset)]
    unknown = sorted(set(args.only) - set(names))
    if unknown:
        p.error(f"--only {' '.join(unknown)}: not a Table 2 run; the runs: {' '.join(names)}")
    rows = []
    for leg in args.legs:
        env = dict(os.environ)
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + LEGS[leg][1]).strip()
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        with tempfile.TemporaryDirectory() as d:
            cmd = [sys.executable, __file__, "--child", leg, "--dir", d, "--preset", args.preset, "--only", *args.only]
            done = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, text=True)
        if done.returncode != 0:
            sys.exit(f"leg {leg}: the child exited with {done.returncode} (its stderr is above)")
        rows.append({"leg": leg, "xla_flags": LEGS[leg][1], **json.loads(done.stdout.strip().splitlines()[-1])})
        print(f"{leg}: {rows[-1]['wall_to_first_chunk_s']:.1f} s to the first chunk's end", file=sys.stderr)
        meta = {"preset": args.preset, "runs": args.only, "device": rows[0]["device"], "jax": rows[0]["jax"]}
        with open(args.out, "w") as f:  # after each leg: a cut call keeps the legs it finished
            json.dump({"meta": meta, "rows": rows}, f, indent=2)
    print(table(meta, rows))


if __name__ == "__main__":
    main()
