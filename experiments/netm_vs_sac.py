"""NETM-SAC against SAC (uniform replay), dynamic scenario, OSR: the paper's Table 2, environment 2.

    python -m experiments.netm_vs_sac --out $OUT/netm_vs_sac                  # GPU: 3 seeds x 1000 episodes
    python -m experiments.netm_vs_sac --episodes 4 --seeds 2 --out /tmp/x     # a quick look

Runs the two methods one after the other through ``netm_jax.runner.train`` (each a jitted,
vmapped program over the seeds, MJX env inside), NETM first: its GAIL pre-fill of M_e to
10,000 transitions is timed and reported (rounds, wall-clock, the generator's success rate).
Writes under ``--out``: the two run folders, ``curves.png``, ``netm_vs_sac.json`` and
``README.md`` with the table beside the paper's 62.69 % vs 43.35 % (final accuracy).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402  (before jax starts)

apply_cpu_flags()

import jax  # noqa: E402

from netm_jax import config_io, envs, plotting, runner  # noqa: E402
from netm_jax.agents.config import AgentConfig  # noqa: E402
from netm_jax.gail_pipeline import GailConfig  # noqa: E402
from netm_jax.replay import ReplayConfig  # noqa: E402
from netm_jax.train_config import TrainConfig  # noqa: E402

PAPER = {"netm": {"accuracy": 0.6269}, "uniform": {"accuracy": 0.4335}}  # Table 2, SAC, environment 2


def config(replay: str, args) -> TrainConfig:
    return TrainConfig(
        env=envs.make_config("dynamic", "osr", "mjx", dynamics=args.dynamics),
        agent=AgentConfig(algo="sac"),
        replay=ReplayConfig(name=replay),
        gail=GailConfig(demo_episodes=args.demo_episodes),
        episodes=args.episodes,
        seeds=args.seeds,
        chunk_episodes=min(50, args.episodes),
    )


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--dynamics", default="kinematic")
    p.add_argument("--demo-episodes", type=int, default=200)
    p.add_argument("--methods", nargs="+", default=["netm", "uniform"], choices=["netm", "uniform"])
    p.add_argument("--out", default="experiments/results/netm_vs_sac")
    args = p.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    device = jax.devices()[0]
    results = {"device": getattr(device, "device_kind", device.platform), "jax": jax.__version__, "args": vars(args), "runs": {}}
    for replay in args.methods:
        cfg = config(replay, args)
        run_dir = out / f"sac-{replay}-osr-dynamic"
        t0 = time.perf_counter()
        summary = runner.train(cfg, str(run_dir), overwrite=True)
        entry = {"summary": summary, "wall_s_total": time.perf_counter() - t0, "config": config_io.to_dict(cfg)}
        if (run_dir / "gail_prefill.json").is_file():
            entry["prefill"] = json.loads((run_dir / "gail_prefill.json").read_text())
        results["runs"][replay] = entry
        (out / "netm_vs_sac.json").write_text(json.dumps(results, indent=2))  # after every run
    runs = [str(out / f"sac-{r}-osr-dynamic") for r in args.methods]
    plotting.plot_runs(runs, str(out / "curves.png"), smooth=20, labels=[f"{r.upper()}-SAC" if r == "netm" else "SAC" for r in args.methods])
    print(table(results))


def table(results: dict) -> str:
    lines = ["| method | accuracy (last 100 eps) | safe rate | reward | success | wall-clock | paper accuracy |", "|---|---|---|---|---|---|---|"]
    for replay, entry in results["runs"].items():
        f = entry["summary"]["final_100"]
        name = "NETM-SAC" if replay == "netm" else "SAC"
        lines.append(
            f"| {name} | {100 * f['accuracy']['mean']:.2f} % (std {100 * f['accuracy']['std_over_seeds']:.1f}) | "
            f"{100 * f['safe_rate']['mean']:.2f} % | {f['reward']['mean']:.0f} | {100 * f['success']['mean']:.1f} % | "
            f"{entry['wall_s_total']:.0f} s | {100 * PAPER[replay]['accuracy']:.2f} % |"
        )
    pre = results["runs"].get("netm", {}).get("prefill")
    if pre:
        lines.append("")
        lines.append(
            f"GAIL pre-fill: {pre['rounds']} rounds, {pre['wall_s_incl_compile']:.1f} s (compile included) to "
            f"{min(pre['expert_pool_size']):,} transitions in M_e; generator success {100 * pre['generator_success_mean']:.1f} %."
        )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
