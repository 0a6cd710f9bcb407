"""Training throughput: environment steps per second of our jitted SAC loop, beside brax's SAC.

    python benchmarks/train_throughput.py --agents 1 --fk mjx kernel     # GPU: the protocol and the num_envs regime
    python benchmarks/train_throughput.py --agents 1 2 --regime-envs 16 --episodes 1 --no-brax   # CPU smoke

Ours: ``make_chunk`` of SAC with uniform replay, timed over ``--episodes`` episodes after a first
(compiling) call, for 1, 8 and 48 vmapped agents in the paper's protocol (one env per agent, one
update per step) and for the ``num_envs`` regime (one agent, ``--regime-envs`` envs, one update
per step). Brax: ``brax.training.agents.sac.train`` on the same environment with matched
settings (256x256 networks, batch 64, one update per step, same num_envs, same replay size),
its steps/s read from its own ``training/sps`` after the compiling epoch. Same process, same
device (brax's compile is about four minutes a row on an H100). Writes
``benchmarks/results/train_throughput/<card>.{md,json}``.
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
import traceback

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

import jax
import numpy as np

from netm_jax import envs, sharding
from netm_jax.envs.config import FK
from netm_jax.agents.config import AgentConfig
from netm_jax.replay import ReplayConfig
from netm_jax.train import make_chunk, seed_keys
from netm_jax.train_config import TrainConfig
from common import Results, add_results_arg, first_and_steady

CAPACITY = 100_000


def ours(agents: int, num_envs: int, dynamics: str, episodes: int, fk: str = "mjx"):
    cfg = TrainConfig(
        env=envs.make_config("static", "osr", "mjx", dynamics=dynamics, fk=fk),
        agent=AgentConfig(algo="sac"),
        replay=ReplayConfig(capacity=CAPACITY),
        seeds=agents,
        num_envs=num_envs,
        episodes=episodes,
        warmup_steps=0,
    )
    init, run = make_chunk(cfg)
    ts = jax.jit(jax.vmap(init))(seed_keys(cfg))
    _, compile_and_first, dt = first_and_steady(sharding.jit_chunk(run), ts, episodes)
    steps = agents * num_envs * 100 * episodes
    return {
        "env_steps_per_s": steps / dt,
        "run_s": dt,
        "compile_and_first_s": compile_and_first,
        "ms_per_sequential_step": 1000 * dt / (100 * episodes),
    }


def _brax_on_new_jax():
    """brax 0.14.2's SAC calls ``jax.device_put_replicated``, which jax 0.11 removed: give it the
    documented replacement (stack one copy per device, put them on those devices)."""
    try:
        jax.device_put_replicated
    except AttributeError:
        import jax.numpy as jnp

        def device_put_replicated(x, devices):
            mesh = jax.sharding.Mesh(np.array(devices), ("devices",))
            sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("devices"))
            return jax.tree.map(lambda a: jax.device_put(jnp.stack([a] * len(devices)), sharding), x)

        jax.device_put_replicated = device_put_replicated


def brax_sac(num_envs: int, dynamics: str, episodes: int, fk: str = "mjx"):
    _brax_on_new_jax()
    from brax.training.agents.sac import networks as sac_networks
    from brax.training.agents.sac import train as sac

    env = envs.make("static", "osr", "mjx", dynamics=dynamics, fk=fk)
    sps = []
    steps = 3 * num_envs * 100 * episodes
    t0 = time.perf_counter()
    sac.train(
        environment=env,
        num_timesteps=steps,
        episode_length=100,
        num_envs=num_envs,
        num_eval_envs=1,
        learning_rate=1.5e-4,
        discounting=0.99,
        batch_size=64,
        num_evals=4,
        tau=0.001,
        min_replay_size=64,
        max_replay_size=CAPACITY,
        grad_updates_per_step=1,
        network_factory=functools.partial(sac_networks.make_sac_networks, hidden_layer_sizes=(256, 256)),
        progress_fn=lambda step, metrics: sps.append(float(metrics.get("training/sps", np.nan))),
    )
    wall = time.perf_counter() - t0
    measured = [s for s in sps if np.isfinite(s)][1:]  # the first training epoch includes compilation
    return {
        "env_steps_per_s": float(np.median(measured)) if measured else float("nan"),
        "wall_s_incl_compile": wall,
        "sps_by_epoch": sps,
    }


def _markdown(args, rows: list) -> str:
    lines = [
        f"SAC training, {args.dynamics} dynamics, replay {CAPACITY:,}, {args.episodes} episodes a timed call after a "
        "compiling one.",
        "",
        "| implementation | fk | regime | agents | envs per agent | env steps/s | ms per sequential step |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error" in r:
            lines.append(
                f"| {r['impl']} | {r['fk']} | {r['regime']} | {r['agents']} | {r['num_envs']} | failed: "
                f"{r['error'][:120]} | - |"
            )
            continue
        ms = f"{r['ms_per_sequential_step']:.2f}" if "ms_per_sequential_step" in r else "-"
        lines.append(
            f"| {r['impl']} | {r['fk']} | {r['regime']} | {r['agents']} | {r['num_envs']} | "
            f"{r['env_steps_per_s']:,.0f} | {ms} |"
        )
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--agents", type=int, nargs="*", default=[1, 8, 48], help="agent counts in the paper protocol (none: skip)"
    )
    p.add_argument("--regime-envs", type=int, default=256)
    p.add_argument("--episodes", type=int, default=2, help="episodes per timed call")
    p.add_argument("--dynamics", default="kinematic")
    p.add_argument(
        "--fk",
        nargs="+",
        default=["mjx"],
        choices=list(FK),
        help="the env's IK kinematics (EnvConfig.fk), each a row of ours and of brax's on that same env",
    )
    p.add_argument("--no-brax", action="store_true")
    p.add_argument("--no-regime", action="store_true", help="skip the num_envs regime")
    p.add_argument(
        "--no-protocol",
        action="store_true",
        help="skip the paper protocol's rows, ours and brax's (the num_envs regime alone)",
    )
    add_results_arg(p)
    return p


def main(argv=None):
    p = _parser()
    args = p.parse_args(argv)
    if args.no_protocol and args.no_regime:
        p.error("--no-protocol with --no-regime leaves nothing to measure")
    out = Results("train_throughput", args.results)
    rows = []

    def record(row):  # written after every row: a run cut short by a time limit keeps what it measured
        rows.append(row)
        print(row, file=sys.stderr, flush=True)
        out.save({"dynamics": args.dynamics, "replay_capacity": CAPACITY, "rows": rows})

    def measure(
        head, fn, *fn_args
    ):  # a row that fails (a kernel that does not compile) is recorded and the rest still run
        try:
            record({**head, **fn(*fn_args)})
        except Exception as e:  # the error is the row's result
            traceback.print_exc()
            record({**head, "error": f"{type(e).__name__}: {str(e)[:500]}"})

    for fk in args.fk:  # ours first at each fk: brax's compile is the long part of a call
        for a in [] if args.no_protocol else args.agents:
            measure(
                {"impl": "netm-jax", "fk": fk, "regime": "paper protocol", "agents": a, "num_envs": 1},
                ours,
                a,
                1,
                args.dynamics,
                args.episodes,
                fk,
            )
        if not args.no_regime:
            measure(
                {"impl": "netm-jax", "fk": fk, "regime": "num_envs", "agents": 1, "num_envs": args.regime_envs},
                ours,
                1,
                args.regime_envs,
                args.dynamics,
                args.episodes,
                fk,
            )
    for fk in args.fk:
        if not args.no_brax and not args.no_protocol:
            measure(
                {"impl": "brax sac", "fk": fk, "regime": "paper protocol", "agents": 1, "num_envs": 1},
                brax_sac,
                1,
                args.dynamics,
                args.episodes,
                fk,
            )
        if not args.no_brax and not args.no_regime:
            measure(
                {"impl": "brax sac", "fk": fk, "regime": "num_envs", "agents": 1, "num_envs": args.regime_envs},
                brax_sac,
                args.regime_envs,
                args.dynamics,
                args.episodes,
                fk,
            )
    out.write_md(_markdown(args, rows))


if __name__ == "__main__":
    main()
