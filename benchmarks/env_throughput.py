"""Environment steps per second: CPU backend, and MJX beside a bare mjx.step rollout (the ceiling).

    python benchmarks/env_throughput.py --out benchmarks/results/env_throughput_cpu.json --batches 1 64
    python benchmarks/env_throughput.py --out $OUT/env_throughput.json            # GPU: all batches

For each batch size and dynamics mode it times ``steps`` environment steps inside one jitted
``lax.scan`` of ``vmap(env.step)`` (compile timed separately; then a 0.1 s warm-up and the median of at
least ``--repeats`` calls and ``--min-time`` seconds), and the ceiling: the same number of
``mjx.step`` substeps of the same scene at the same batch, writing only ``ctrl`` (what physics
alone costs). Ratio = env steps/s / ceiling env-equivalent steps/s, measured in the same run.
The kinematic mode's ceiling is the same bare physics rollout, so a ratio above 1 there means
the fast path beats physics. Each env row is run with each ``--fk`` (the IK's forward kinematics:
the unrolled hinge chain, ``envs/chain_fk.py``, or ``mjx.kinematics``), same run. Prints a
Markdown table and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402  (before jax starts)

apply_cpu_flags()

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from netm_jax import envs
from netm_jax.envs.config import FK


def time_calls(fn, *args, repeats: int, min_time: float = 0.0, runs: list | None = None):
    """(compile and first call s, median s a call, last output). After the first call, calls run
    untimed for 0.1 s (the GPU's clocks come up from a compile's idle), then at least ``repeats``
    timed calls and as many more as fill ``min_time`` seconds (at most 1000): a 20-step call of a
    fast step takes about 2 ms, of which a fixed per-call cost (dispatch, the loop's first launch)
    is a few hundred microseconds and varies from call to call (step_profile.py's H100 traces).
    ``runs``, where given, receives each timed call's seconds."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 0.1:
        out = jax.block_until_ready(fn(*args))
    runs, start = [] if runs is None else runs, time.perf_counter()
    while len(runs) < repeats or (time.perf_counter() - start < min_time and len(runs) < 1000):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - t0)
    return compile_s, float(np.median(runs)), out


def env_rollout(dynamics: str, batch: int, steps: int, fk: str = "chain"):
    """The timed program: ``steps`` env steps of ``vmap(env.step)`` in one jitted scan, with its inputs
    (``step_profile.py`` traces the same program)."""
    env = envs.make("dynamic", "gsr", "mjx", dynamics=dynamics, fk=fk)
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    state = jax.jit(jax.vmap(env.reset))(keys)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (steps, batch, 3), minval=-0.1, maxval=0.1)

    @jax.jit
    def run(state, actions):
        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            return s, s.reward

        return jax.lax.scan(body, state, actions)[1].sum()

    return env, run, state, actions


def bench_env(dynamics: str, batch: int, steps: int, repeats: int, fk: str = "chain", min_time: float = 0.0):
    env, run, state, actions = env_rollout(dynamics, batch, steps, fk)
    compile_s, run_s, _ = time_calls(run, state, actions, repeats=repeats, min_time=min_time)
    return {"compile_s": compile_s, "run_s": run_s, "env_steps_per_s": batch * steps / run_s, "n_substeps": env.n_substeps}


def bench_ceiling(batch: int, steps: int, repeats: int, min_time: float = 0.0):
    """Bare physics: the scene's mjx.step, same substeps per env step, writing ctrl only."""
    env = envs.make("dynamic", "gsr", "mjx")
    mx, n_sub = env.mx, env.n_substeps
    d0 = mjx.make_data(mx).replace(qpos=env.consts.q_rest, ctrl=env.consts.q_rest)
    data = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), d0)
    ctrls = env.consts.q_rest + 0.01 * jax.random.normal(jax.random.PRNGKey(2), (steps, batch, 7))

    @jax.jit
    def run(data, ctrls):
        def body(d, c):
            d = d.replace(ctrl=c)
            d = jax.lax.fori_loop(0, n_sub, lambda _, x: jax.vmap(mjx.step, in_axes=(None, 0))(mx, x), d)
            return d, d.qpos[:, 0]

        return jax.lax.scan(body, data, ctrls)[1].sum()

    compile_s, run_s, _ = time_calls(run, data, ctrls, repeats=repeats, min_time=min_time)
    return {"compile_s": compile_s, "run_s": run_s, "env_steps_per_s": batch * steps / run_s, "substeps_per_s": batch * steps * n_sub / run_s}


def bench_cpu_backend(dynamics: str, steps: int):
    env = envs.make("dynamic", "gsr", "cpu", dynamics=dynamics)
    s = env.reset(jax.random.PRNGKey(0))
    rng = np.random.default_rng(0)
    for _ in range(3):  # compile the jitted task pieces
        s = env.step(s, rng.uniform(-0.1, 0.1, 3))
    t0 = time.perf_counter()
    for _ in range(steps):
        s = env.step(s, rng.uniform(-0.1, 0.1, 3))
    dt = time.perf_counter() - t0
    return {"run_s": dt, "env_steps_per_s": steps / dt}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024, 4096, 16384])
    # 100 steps a call since 2026-12-22: at 20 the fixed cost of a call was 20-30 % of a fast row's time
    # (the kernel's kinematic step on an H100: 90 us a step at 20 steps, 69 us at 100; results/env_throughput_kernel_h100.md).
    p.add_argument("--steps", type=int, default=100, help="env steps per timed scan (one call)")
    p.add_argument("--repeats", type=int, default=3, help="timed calls, at least")
    p.add_argument("--min-time", type=float, default=0.5, help="seconds of timed calls, at least (more calls where short)")
    p.add_argument("--cpu-steps", type=int, default=200, help="steps for the CPU backend (0 skips it)")
    p.add_argument("--fk", nargs="+", default=["chain", "mjx"], choices=list(FK))
    p.add_argument("--dynamics", nargs="+", default=["physics", "kinematic"], choices=["physics", "kinematic"])
    p.add_argument("--out", default="benchmarks/results/env_throughput.json")
    args = p.parse_args(argv)
    for name in ("steps", "repeats"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be at least 1, got {getattr(args, name)}")
    if args.min_time < 0:
        p.error(f"--min-time must be at least 0, got {args.min_time}")

    device = jax.devices()[0]
    meta = {
        "device": getattr(device, "device_kind", str(device)),
        "platform": device.platform,
        "jax": jax.__version__,
        "python": platform.python_version(),
        "steps_per_scan": args.steps,
        "min_time_s": args.min_time,
    }
    rows = []
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)

    def save():  # after every row, so a run cut short by a time limit keeps what it measured
        with open(args.out, "w") as f:
            json.dump({"meta": meta, "rows": rows}, f, indent=2)

    if args.cpu_steps:
        for dyn in ("physics", "kinematic"):
            r = bench_cpu_backend(dyn, args.cpu_steps)
            rows.append({"backend": "cpu", "dynamics": dyn, "batch": 1, **r})
            save()
            print(f"cpu backend {dyn}: {r['env_steps_per_s']:.1f} env steps/s", file=sys.stderr)
    for batch in args.batches:
        ceiling = bench_ceiling(batch, args.steps, args.repeats, args.min_time)
        rows.append({"backend": "mjx-bare-step", "dynamics": "physics", "batch": batch, **ceiling})
        for dyn in args.dynamics:
            for fk in args.fk:
                r = bench_env(dyn, batch, args.steps, args.repeats, fk, args.min_time)
                r["ratio_to_ceiling"] = r["env_steps_per_s"] / ceiling["env_steps_per_s"]
                rows.append({"backend": "mjx", "dynamics": dyn, "fk": fk, "batch": batch, **r})
                save()
                print(f"batch {batch} {dyn} fk={fk}: {r['env_steps_per_s']:.0f}/s ratio {r['ratio_to_ceiling']:.2f}", file=sys.stderr)

    print(f"\nEnvironment throughput on {meta['device']} ({meta['platform']}), jax {meta['jax']}\n")
    print("| backend | dynamics | fk | batch | env steps/s | ratio to bare mjx.step | compile (s) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        ratio = f"{r['ratio_to_ceiling']:.2f}" if "ratio_to_ceiling" in r else "-"
        comp = f"{r['compile_s']:.1f}" if "compile_s" in r else "-"
        print(f"| {r['backend']} | {r['dynamics']} | {r.get('fk', '-')} | {r['batch']} | {r['env_steps_per_s']:,.0f} | {ratio} | {comp} |")
    save()


if __name__ == "__main__":
    main()
