"""The first GAIL round call of two NETM runs in one process, NETM-DDPG then NETM-SAC, with JAX's
persistent compilation cache on and off. ``runner.jit_gail_rounds`` jits the round over (GAIL
state, M_e) alone, so the two runs' programs are one HLO: with the cache the second run reads it
instead of compiling it again (docs/training.md, "Runs in one program").

    python benchmarks/gail_round_compile.py --out benchmarks/results/gail_round_compile_cpu.json   # CPU, about 2 min
    python benchmarks/gail_round_compile.py --preset paper --out $OUT/gail_round_compile.json      # GPU

Each mode runs in a fresh subprocess (the cache is process-wide, set before any compile), the
cache in a fresh temporary folder. Prints a Markdown table and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

ALGOS = ("ddpg", "sac")


def one_mode(preset: str, cache_dir: str) -> list:
    """In this process: build both runs and time each one's first and second round call."""
    from netm_jax.xla_flags import apply_cpu_flags

    apply_cpu_flags()
    import jax

    if cache_dir:
        jax.config.update("jax_compilation_cache_dir", cache_dir)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    from experiments import grid
    from netm_jax import runner, train

    rows = []
    for algo in ALGOS:
        cfg = grid.PRESETS[preset].config("dynamic", "osr", algo, "netm", scenario_sweep=("static", "dynamic"))
        pipe = train.make_pipeline(cfg)
        ts = runner.initial_state(cfg, pipe)
        rounds = runner.jit_gail_rounds(train.make_learner(cfg, cfg.env.observation_size, pipe))
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            ts, s = rounds(ts, 1)
            jax.block_until_ready(s)
            times.append(time.perf_counter() - t0)
        rows.append({"run": f"{algo}-netm", "first_call_s": times[0], "second_call_s": times[1]})
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="smoke", choices=("smoke", "paper"))
    p.add_argument("--out", default="gail_round_compile.json")
    p.add_argument("--mode", choices=("cache", "no-cache"), help=argparse.SUPPRESS)  # the subprocess's own
    p.add_argument("--cache-dir", default="", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.mode:
        print(json.dumps(one_mode(args.preset, args.cache_dir)))
        return
    import jax

    from timing import cpu_machine

    results = {}
    for mode in ("cache", "no-cache"):
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, __file__, "--preset", args.preset, "--mode", mode, "--cache-dir", tmp if mode == "cache" else ""]
            env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}  # gpu_session.sh sets one
            out = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env).stdout
            results[mode] = json.loads(out.strip().splitlines()[-1])
    device = jax.devices()[0]
    machine = cpu_machine() if device.platform == "cpu" else device.device_kind
    print(f"# First GAIL round call of two NETM runs in one process ({machine}, preset {args.preset})\n")
    print("| compilation cache | run | first call s | second call s |")
    print("|---|---|---|---|")
    for mode, rows in results.items():
        for r in rows:
            print(f"| {mode} | {r['run']} | {r['first_call_s']:.1f} | {r['second_call_s']:.2f} |")
    with open(args.out, "w") as f:
        json.dump({"machine": machine, "preset": args.preset, "jax": jax.__version__, "results": results}, f, indent=2)


if __name__ == "__main__":
    main()
