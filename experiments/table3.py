"""The paper's Table 3: the per-step time cost of the replay mechanisms.

    python -m experiments.table3                        # experiments/results/table3/<card>.{md,json}
    python -m experiments.table3 --fill 2000 --steps 5 --episodes 1 --out /tmp/t3     # CPU, a minute

For uniform, PER and NETM with DDPG and SAC (one agent, batch 64, buffers pre-filled with
``--fill`` random transitions), each timed as the mean over a jitted ``lax.scan`` of
``--steps`` iterations (median of 3 calls after compilation):

- sampling time: the mechanism's ``sample`` (for PER the stratified descent and importance
  weights; for NETM the pool weights and the per-slot pool draw);
- update time: the agent's ``update`` plus the mechanism's ``after_update`` (PER's priority
  write-back);
- total time: one whole training step of the paper's protocol (environment step in the MJX
  env, kinematic dynamics, add to replay, sample, update), from the training loop itself.

Writes ``<card>.json`` and ``<card>.md`` under ``--out``: our figures beside the paper's Table 3 (ms on an
A100, their setup; what their unit measures is not said, so only the orderings compare).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import re
import sys
import time

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

import jax
import jax.numpy as jnp

from netm_jax import agents, envs, replay
from netm_jax.agents.base import Transition
from netm_jax.agents.config import AgentConfig
from netm_jax.replay import ReplayConfig, ring_buffer
from netm_jax.train import make_chunk, seed_keys
from netm_jax.train_config import TrainConfig

PAPER = {  # Table 3: total, sampling, update (ms)
    ("netm", "ddpg"): (1356.21, 6.17, 1007.65),
    ("uniform", "ddpg"): (1306.08, 4.84, 974.82),
    ("per", "ddpg"): (1456.39, 31.51, 1269.87),
    ("netm", "sac"): (1986.57, 137.35, 1754.36),
    ("uniform", "sac"): (2246.11, 148.21, 2002.02),
    ("per", "sac"): (2037.74, 141.53, 1797.97),
}
OBS = 30


def _timed(fn, *args, repeats: int = 3):
    """Median wall time of ``repeats`` calls after a compiling one."""
    out = jax.block_until_ready(fn(*args))
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - t0)
    return sorted(runs)[len(runs) // 2], out


def _filled(mech, name, fill, key):
    k1, k2 = jax.random.split(key)
    items = Transition(
        jax.random.normal(k1, (fill, OBS)),
        jax.random.uniform(k2, (fill, 3), minval=-0.1, maxval=0.1),
        jax.random.normal(k2, (fill,)),
        jax.random.normal(k1, (fill, OBS)),
        jnp.zeros((fill,)),
    )
    example = jax.tree.map(lambda x: x[0], items)
    s = mech.init(example)
    if name in ("uniform", "per"):
        s = mech.add_step(s, items)
        if name == "per":
            s = mech.after_update(s, jnp.arange(fill), {"td_error": jax.random.exponential(k1, (fill,))}, True)
        return s
    half = fill // 2
    first = jax.tree.map(lambda x: x[:half], items)
    second = jax.tree.map(lambda x: x[half:], items)
    expert_items = jax.tree.map(lambda x: x[: min(10_000, fill)], items)
    return s.replace(
        pools=(
            ring_buffer.add(s.pools[0], expert_items),
            ring_buffer.add(s.pools[1], first),
            ring_buffer.add(s.pools[2], second),
        )
    )


def component_times(name: str, algo: str, fill: int, steps: int):
    cfg = ReplayConfig(name=name, capacity=max(fill, 1000))
    mech = replay.make(cfg, 1, 100, steps)
    agent = agents.get(algo)
    a_state = agent.init(jax.random.PRNGKey(0), OBS, 3, AgentConfig(algo=algo), -0.1 * jnp.ones(3), 0.1 * jnp.ones(3))
    r_state = _filled(mech, name, fill, jax.random.PRNGKey(1))

    @jax.jit
    def sampling(r, key):
        def body(r, k):
            r, batch, w, info = mech.sample(r, k, 64)
            return r, jnp.sum(batch.reward * w)

        return jax.lax.scan(body, r, jax.random.split(key, steps))[1].sum()

    _, batch, w, info = mech.sample(r_state, jax.random.PRNGKey(2), 64)

    @jax.jit
    def updating(a, r):
        def body(c, _):
            a, r = c
            a, out = agent.update(a, batch, w)
            r = mech.after_update(r, info, out, True)
            return (a, r), out["critic_loss"]

        return jax.lax.scan(body, (a, r), None, length=steps)[1].sum()

    t_s, _ = _timed(sampling, r_state, jax.random.PRNGKey(3))
    t_u, _ = _timed(updating, a_state, r_state)
    return 1000 * t_s / steps, 1000 * t_u / steps


def total_time(name: str, algo: str, episodes: int):
    cfg = TrainConfig(
        env=envs.make_config("static", "osr", "mjx", dynamics="kinematic"),
        agent=AgentConfig(algo=algo),
        replay=ReplayConfig(name=name, capacity=100_000),
        seeds=1,
        episodes=episodes,
        warmup_steps=0,
    )
    init, run = make_chunk(cfg)
    ts = jax.jit(jax.vmap(init))(seed_keys(cfg))
    chunk = jax.jit(jax.vmap(run, in_axes=(0, None)), static_argnums=1)
    dt, _ = _timed(chunk, ts, episodes)
    return 1000 * dt / (100 * episodes)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fill", type=int, default=100_000)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--episodes", type=int, default=2, help="episodes timed for the total per step")
    p.add_argument("--algos", nargs="+", default=["ddpg", "sac"], choices=["ddpg", "sac"])
    p.add_argument("--replays", nargs="+", default=["netm", "uniform", "per"], choices=["netm", "uniform", "per"])
    p.add_argument("--out", default="experiments/results/table3", help="folder of <card>.md and <card>.json")
    args = p.parse_args(argv)
    device = jax.devices()[0]
    kind = getattr(device, "device_kind", device.platform)
    card = (
        "cpu"
        if device.platform == "cpu"
        else re.sub(r"[^a-z0-9]+", "-", kind.removeprefix("NVIDIA ").split()[0].lower())
    )
    meta = {
        "command": "python -m experiments.table3 " + " ".join(argv if argv is not None else sys.argv[1:]),
        "device": kind,
        "jax": jax.__version__,
        "python": platform.python_version(),
        "fill": args.fill,
        "date": time.strftime("%Y-%m-%d"),
    }
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for algo in args.algos:
        for name in args.replays:
            s_ms, u_ms = component_times(name, algo, args.fill, args.steps)
            tot = total_time(name, algo, args.episodes)
            rows.append({"replay": name, "algo": algo, "sampling_ms": s_ms, "update_ms": u_ms, "total_ms": tot})
            print(rows[-1], file=sys.stderr, flush=True)
            (out / f"{card}.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))  # after every row
    label = {"netm": "NETM", "uniform": "", "per": "PER"}
    lines = [
        f"`{meta['command'].strip()}` on {kind}, jax {meta['jax']}, {meta['date']}. Per training step, buffers holding "
        f"{args.fill:,} transitions; the paper's Table 3 (A100, its own setup) beside.",
        "",
        "| method | total (ms) | sampling (ms) | update (ms) | paper total | paper sampling | paper update |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        name = f"{label[r['replay']]}-{r['algo'].upper()}".lstrip("-")
        pt, ps, pu = PAPER[(r["replay"], r["algo"])]
        lines.append(
            f"| {name} | {r['total_ms']:.3f} | {r['sampling_ms']:.4f} | {r['update_ms']:.3f} | {pt} | {ps} | {pu} |"
        )
    (out / f"{card}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
