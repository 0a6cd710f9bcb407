"""NETM-SAC against SAC (uniform replay), dynamic scenario, OSR: the paper's Table 2, environment 2.

    python -m experiments.netm_vs_sac --out $OUT/netm_vs_sac                  # GPU: 3 seeds x 1000 episodes
    python -m experiments.netm_vs_sac --episodes 4 --seeds 2 --out /tmp/x     # a quick look

Runs the two methods one after the other through ``netm_jax.runner.train`` (each a jitted,
vmapped program over the seeds, MJX env inside; a run already complete in ``--out`` is kept, so a
device session cut after the first continues with the second), NETM first: its GAIL pre-fill of M_e to
10,000 transitions is timed and reported (rounds, wall-clock, the generator's success rate).
Writes under ``--out``: the two run folders, ``curves.png``, ``netm_vs_sac.json`` and
``README.md`` with the table beside the paper's 62.69 % vs 43.35 % (final accuracy).
"""

from __future__ import annotations

import argparse
import json
import pathlib

from netm_jax.xla_flags import apply_cpu_flags  # noqa: E402  (before jax starts)

apply_cpu_flags()

import jax  # noqa: E402

from experiments import grid  # noqa: E402
from netm_jax import envs, plotting  # noqa: E402
from netm_jax.agents.config import AgentConfig  # noqa: E402
from netm_jax.gail_pipeline import GailConfig  # noqa: E402
from netm_jax.replay import ReplayConfig  # noqa: E402
from netm_jax.train_config import TrainConfig  # noqa: E402

PAPER = {"netm": {"accuracy": 0.6269}, "uniform": {"accuracy": 0.4335}}  # Table 2, SAC, environment 2


def run_name(replay: str) -> str:
    return f"sac-{replay}-osr-dynamic"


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
    # A run complete in --out (an earlier device session's) is kept; the next one continues.
    results = grid.run_all([(run_name(r), [r], config(r, args)) for r in args.methods], out, "netm_vs_sac.json")
    for name, entry in results["runs"].items():
        if (out / name / "gail_prefill.json").is_file():
            entry["prefill"] = json.loads((out / name / "gail_prefill.json").read_text())
    results.update(jax=jax.__version__, args=vars(args))
    (out / "netm_vs_sac.json").write_text(json.dumps(results, indent=2))
    done = [r for r in ("netm", "uniform") if run_name(r) in results["runs"]]
    plotting.plot_runs([str(out / run_name(r)) for r in done], str(out / "curves.png"), smooth=20,
                       labels=["NETM-SAC" if r == "netm" else "SAC" for r in done])  # fmt: skip
    md = f"# NETM-SAC vs SAC, dynamic scenario, OSR\n\nMade by `python -m experiments.netm_vs_sac`.\n\n{table(results)}\n"
    (out / "README.md").write_text(md)
    print(md)
    grid.exit_if_failed(results)


def table(results: dict) -> str:
    lines = ["| method | accuracy (last 100 eps) | safe rate | reward | success | wall-clock | card | paper accuracy |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, entry in results["runs"].items():
        replay = entry["key"][0]
        f = entry["summary"]["final_100"]
        lines.append(
            f"| {'NETM-SAC' if replay == 'netm' else 'SAC'} | {100 * f['accuracy']['mean']:.2f} % (std {100 * f['accuracy']['std_over_seeds']:.1f}) | "
            f"{100 * f['safe_rate']['mean']:.2f} % | {f['reward']['mean']:.0f} | {100 * f['success']['mean']:.1f} % | "
            f"{entry['wall_s']:.0f} s | {entry['card']} | {100 * PAPER[replay]['accuracy']:.2f} % |"
        )
    pre = results["runs"].get(run_name("netm"), {}).get("prefill")
    if pre:
        lines.append("")
        lines.append(
            f"GAIL pre-fill: {pre['rounds']} rounds, {pre['wall_s_incl_compile']:.1f} s (compile included) to "
            f"{min(pre['expert_pool_size']):,} transitions in M_e; generator success {100 * pre['generator_success_mean']:.1f} %."
        )
    return "\n".join(lines + grid.failure_section(results))


if __name__ == "__main__":
    main()
