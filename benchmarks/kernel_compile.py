"""The IK kernel alone (``envs/ik_kernel.py``, ``fk="kernel"``): how long it takes to lower and to
compile, by its number of IK iterations and with or without the final frames, and its time a call.

    python benchmarks/kernel_compile.py --out $OUT/kernel_compile.json                 # GPU
    python benchmarks/kernel_compile.py --variants 1:0 --batch 16 --timeout 120        # CPU (the interpreter)

Why: in session 40 the env step with the unrolled kernel did not finish compiling on an H200, and
from outside it could not be told which part was slow. Each variant runs in a process of its own
under ``--timeout``, so one that hangs in the compiler is a row that says so and the others still
run. A variant ``I:F`` is I iterations (the loop's trip count; the body is compiled once whatever
I is) and F = 1 with the site's and geoms' frames at the result (kinematic dynamics), 0 without.
Per variant: seconds to trace and lower, to compile (on a GPU this holds Triton's compile of the
kernel), the first call, and the steady time a call at ``--batch`` environments. Beside it, the
same arithmetic as ordinary XLA ops (``ik_kernel.solve`` vmapped, no kernel), compiled and timed
in the same process. Prints a Markdown table and writes JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import subprocess
import sys
import time

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402  (before jax starts)

apply_cpu_flags()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402


def parse_variant(text: str):
    try:
        iterations, frames = (int(x) for x in text.split(":"))
        assert iterations >= 1 and frames in (0, 1)
    except (ValueError, AssertionError):
        message = f"--variants: {text!r} is not ITERATIONS:FRAMES with ITERATIONS >= 1, FRAMES 0 or 1"
        raise argparse.ArgumentTypeError(message) from None
    return iterations, frames


def _steady_us(f, args, calls: int) -> float:
    jax.block_until_ready(f(*args))
    t0 = time.perf_counter()
    for _ in range(calls):
        out = f(*args)
    jax.block_until_ready(out)
    return 1e6 * (time.perf_counter() - t0) / calls


def _stage(name: str) -> None:
    """The child's progress on stderr: a variant cut by its timeout says which stage it was in."""
    print(f"stage: {name}", file=sys.stderr, flush=True)


def measure(iterations: int, frames: int, batch: int, calls: int) -> dict:
    """One variant, in this process: the kernel's lower, compile, first and steady call; then the XLA ops'."""
    _stage("making the env")
    from netm_jax import envs
    from netm_jax.envs import ik_kernel

    env = envs.make("static", "osr", "mjx", dynamics="kinematic", fk="kernel")
    c = env.consts
    p = ik_kernel.plan(env._chain, env.cfg, c.q_rest, c.q_low, c.q_high, c.rot_des, final_frames=bool(frames))
    p = dataclasses.replace(p, iterations=iterations)
    rng = np.random.default_rng(0)
    q = rng.uniform(env.scene.joint_low, env.scene.joint_high, size=(batch, env.scene.model.nq))
    q = jnp.asarray(q, jnp.float32)
    target = jnp.asarray(rng.uniform([-0.2, -0.6, 0.1], [0.8, 0.6, 0.9], size=(batch, 3)), jnp.float32)
    row = {"iterations": iterations, "final_frames": bool(frames), "batch": batch}

    kernel = jax.jit(ik_kernel.build(p))
    _stage("tracing and lowering the kernel")
    t0 = time.perf_counter()
    lowered = kernel.lower(q, target)
    row["lower_s"] = time.perf_counter() - t0
    _stage(f"compiling the kernel (lowered in {row['lower_s']:.1f} s)")
    t0 = time.perf_counter()
    compiled = lowered.compile()
    row["compile_s"] = time.perf_counter() - t0
    _stage(f"running the kernel (compiled in {row['compile_s']:.1f} s)")
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(q, target))
    row["first_call_s"] = time.perf_counter() - t0
    row["kernel_us"] = _steady_us(compiled, (q, target), calls)

    def xla(q, target):  # the same arithmetic as XLA ops, one environment, vmapped
        out = ik_kernel.solve(p, list(q), target)
        return jnp.stack(out[0])

    _stage("compiling the XLA ops")
    t0 = time.perf_counter()
    xla_compiled = jax.jit(jax.vmap(xla)).lower(q, target).compile()
    row["xla_compile_s"] = time.perf_counter() - t0
    row["xla_us"] = _steady_us(xla_compiled, (q, target), calls)
    q_kernel = np.asarray(compiled(q, target)[0])
    row["max_abs_diff_q"] = float(np.abs(q_kernel - np.asarray(xla_compiled(q, target))).max())
    return row


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--variants", type=parse_variant, nargs="+", default=[parse_variant(v) for v in ("1:0", "4:0", "4:1")],
                   help="ITERATIONS:FRAMES, each in a process of its own")  # fmt: skip
    p.add_argument("--batch", type=int, default=48, help="environments a call")
    p.add_argument("--calls", type=int, default=200, help="calls the steady time is the mean of")
    p.add_argument("--timeout", type=float, default=150.0,
                   help="seconds a variant may take before it is a row saying so")  # fmt: skip
    p.add_argument("--one", type=parse_variant, help=argparse.SUPPRESS)  # the child: measure one, print its JSON
    p.add_argument("--out", default="benchmarks/results/kernel_compile.json")
    args = p.parse_args(argv)
    if args.batch < 1:
        raise SystemExit(f"kernel_compile: --batch must be >= 1, got {args.batch}")
    if args.one:
        print(json.dumps(measure(*args.one, args.batch, args.calls)), flush=True)
        return
    device = jax.devices()[0]
    meta = {"device": getattr(device, "device_kind", device.platform), "jax": jax.__version__, "python": platform.python_version(),
            "batch": args.batch, "calls": args.calls, "timeout_s": args.timeout}  # fmt: skip
    rows = []
    for iterations, frames in args.variants:
        cmd = [sys.executable, __file__, "--one", f"{iterations}:{frames}",
               "--batch", str(args.batch), "--calls", str(args.calls)]  # fmt: skip
        t0 = time.perf_counter()
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
            lines = [ln for ln in done.stdout.splitlines() if ln.startswith("{")]
            last = done.stderr.strip().splitlines()[-1:]  # the child's last line: its exception
            failed = {"error": last[0] if last else f"exit status {done.returncode}"}
            row = json.loads(lines[-1]) if done.returncode == 0 and lines else failed
        except subprocess.TimeoutExpired as cut:
            err = cut.stderr.decode() if isinstance(cut.stderr, bytes) else (cut.stderr or "")
            stages = [ln[len("stage: ") :] for ln in err.splitlines() if ln.startswith("stage: ")]
            row = {"error": f"not done in {args.timeout:.0f} s" + (f", while {stages[-1]}" if stages else "")}
        row.update(iterations=iterations, final_frames=bool(frames), process_s=time.perf_counter() - t0)
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
        with open(args.out, "w") as f:  # after every variant: a cut call keeps what it measured
            json.dump({"meta": meta, "rows": rows}, f, indent=2)
    print(f"\n# The IK kernel alone, batch {args.batch} ({meta['device']})\n")
    print("| iterations | final frames | lower | compile | first call | kernel a call | XLA ops: compile | XLA ops a call | max abs diff |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "error" in r:
            print(f"| {r['iterations']} | {'yes' if r['final_frames'] else 'no'} | {r['error']} (process {r['process_s']:.0f} s) | | | | | | |")
            continue
        print(f"| {r['iterations']} | {'yes' if r['final_frames'] else 'no'} | {r['lower_s']:.1f} s | {r['compile_s']:.1f} s | {r['first_call_s']:.2f} s | "
              f"{r['kernel_us']:.0f} us | {r['xla_compile_s']:.1f} s | {r['xla_us']:.0f} us | {r['max_abs_diff_q']:.1e} |")  # fmt: skip


if __name__ == "__main__":
    main()
