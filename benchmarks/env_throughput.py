"""Environment steps per second: CPU backend, and MJX beside a bare mjx.step rollout (the ceiling).

    python benchmarks/env_throughput.py --batches 1 48 --fk chain mjx               # CPU: the IK's two XLA forms
    python benchmarks/env_throughput.py --batches 48 4096 16384 --fk mjx kernel     # GPU: the README's row

For each batch size and dynamics mode it times ``steps`` environment steps inside one jitted
``lax.scan`` of ``vmap(env.step)`` (compile timed separately; then a 0.1 s warm-up and the median of at
least ``--repeats`` calls and ``--min-time`` seconds), and the ceiling: the same number of
``mjx.step`` substeps of the same scene at the same batch, writing only ``ctrl`` (what physics
alone costs). Ratio = env steps/s / ceiling env-equivalent steps/s, measured in the same run.
The kinematic mode's ceiling is the same bare physics rollout, so a ratio above 1 there means
the fast path beats physics. Each env row is run with each ``--fk`` (the IK's forward kinematics:
the unrolled hinge chain, ``envs/chain_fk.py``; ``mjx.kinematics``; or the IK as one GPU kernel,
``envs/ik_kernel.py``), same run. Writes ``benchmarks/results/env_throughput/<card>.{md,json}``.
"""

from __future__ import annotations

import argparse
import sys
import time

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from common import Results, add_results_arg, time_calls

from netm_jax import envs
from netm_jax.envs.config import FK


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
    return {
        "compile_s": compile_s,
        "run_s": run_s,
        "env_steps_per_s": batch * steps / run_s,
        "n_substeps": env.n_substeps,
    }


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
    return {
        "compile_s": compile_s,
        "run_s": run_s,
        "env_steps_per_s": batch * steps / run_s,
        "substeps_per_s": batch * steps * n_sub / run_s,
    }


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


def table(rows: list) -> str:
    lines = [
        "| backend | dynamics | fk | batch | env steps/s | ratio to bare mjx.step | compile (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = f"{r['ratio_to_ceiling']:.2f}" if "ratio_to_ceiling" in r else "-"
        comp = f"{r['compile_s']:.1f}" if "compile_s" in r else "-"
        lines.append(
            f"| {r['backend']} | {r['dynamics']} | {r.get('fk', '-')} | {r['batch']} | {r['env_steps_per_s']:,.0f} | "
            f"{ratio} | {comp} |"
        )
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024, 4096, 16384])
    # 100 steps a call: at 20 the fixed cost of a call was 20-30 % of a fast row's time.
    p.add_argument("--steps", type=int, default=100, help="env steps per timed scan (one call)")
    p.add_argument("--repeats", type=int, default=3, help="timed calls, at least")
    p.add_argument(
        "--min-time", type=float, default=0.5, help="seconds of timed calls, at least (more calls where short)"
    )
    p.add_argument("--cpu-steps", type=int, default=200, help="steps for the CPU backend (0 skips it)")
    p.add_argument("--fk", nargs="+", default=["chain", "mjx"], choices=list(FK))
    p.add_argument("--dynamics", nargs="+", default=["physics", "kinematic"], choices=["physics", "kinematic"])
    add_results_arg(p)
    args = p.parse_args(argv)
    for name in ("steps", "repeats"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be at least 1, got {getattr(args, name)}")
    if args.min_time < 0:
        p.error(f"--min-time must be at least 0, got {args.min_time}")
    out = Results("env_throughput", args.results)
    settings = {"steps_per_scan": args.steps, "min_time_s": args.min_time}
    rows = []
    if args.cpu_steps:
        for dyn in ("physics", "kinematic"):
            r = bench_cpu_backend(dyn, args.cpu_steps)
            rows.append({"backend": "cpu", "dynamics": dyn, "batch": 1, **r})
            out.save({**settings, "rows": rows})
            print(f"cpu backend {dyn}: {r['env_steps_per_s']:.1f} env steps/s", file=sys.stderr)
    for batch in args.batches:
        ceiling = bench_ceiling(batch, args.steps, args.repeats, args.min_time)
        rows.append({"backend": "mjx-bare-step", "dynamics": "physics", "batch": batch, **ceiling})
        for dyn in args.dynamics:
            for fk in args.fk:
                r = bench_env(dyn, batch, args.steps, args.repeats, fk, args.min_time)
                r["ratio_to_ceiling"] = r["env_steps_per_s"] / ceiling["env_steps_per_s"]
                rows.append({"backend": "mjx", "dynamics": dyn, "fk": fk, "batch": batch, **r})
                out.save({**settings, "rows": rows})
                print(
                    f"batch {batch} {dyn} fk={fk}: {r['env_steps_per_s']:.0f}/s ratio {r['ratio_to_ceiling']:.2f}",
                    file=sys.stderr,
                )
    out.write_md(
        f"{args.steps} env steps a timed call; the median of at least {args.repeats} calls and {args.min_time} s. "
        "Ratio: over the bare `mjx.step` rollout of the same scene, substeps and batch, same run.\n\n" + table(rows)
    )


if __name__ == "__main__":
    main()
