"""The paper's Table 2 (and Figures 6-7): 8 methods x 2 scenarios x 3 seeds, OSR, after 1000 episodes.

    python -m experiments.table2 --preset paper --out experiments/results/table2     # GPU, runs across sessions
    python -m experiments.table2 --preset smoke --out /tmp/table2                     # CPU, a few minutes

Methods: {NTM, NETM, PER, plain} x {DDPG, SAC}; PER is run at every ``alpha_per`` of the sweep
(the paper's row is the best, by final accuracy; the sweep is shown too). Each (method, scenario)
is one ``netm_jax.runner.train`` call, its seeds vmapped in one jitted program (the paper's
protocol: one environment per agent, one update per step). Runs already complete in ``--out`` are
kept, so a grid interrupted by the end of a device session continues where it stopped (a partly
done run is resumed from its checkpoint). Writes ``table2.md`` (ours beside the paper's values,
wall-clock per run and card), ``table2.json``, and one learning-curve figure per scenario
(``figure6_scenario1.png``, ``figure7_scenario2.png``).
"""

from __future__ import annotations

import argparse
import dataclasses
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

SCENARIOS = {"static": "Environment 1", "dynamic": "Environment 2"}
REPLAYS = ("ntm", "netm", "uniform", "per")
ALGOS = ("ddpg", "sac")
# Table 2 of the paper: (R_c, A_c %, S_c %) per environment.
PAPER = {
    ("ddpg", "ntm"): ((-804, 44.68, 99.80), (-856, 50.76, 99.57)),
    ("ddpg", "netm"): ((-405, 59.93, 99.43), (-616, 55.89, 99.68)),
    ("ddpg", "uniform"): ((-1161, 32.15, 98.81), (-2144, 22.18, 97.40)),
    ("ddpg", "per"): ((-885, 43.22, 99.81), (-1209, 34.30, 96.93)),
    ("sac", "ntm"): ((-565, 67.25, 99.85), (-636, 57.94, 99.86)),
    ("sac", "netm"): ((-360, 70.51, 99.96), (-500, 62.69, 99.86)),
    ("sac", "uniform"): ((-701, 61.43, 99.88), (-939, 43.35, 99.58)),
    ("sac", "per"): ((-596, 63.26, 99.82), (-808, 50.26, 99.65)),
}


@dataclasses.dataclass(frozen=True)
class Preset:
    backend: str
    episodes: int
    seeds: int
    alphas: tuple
    capacity: int = 1_000_000
    episode_length: int = 100
    warmup_steps: int = 1000
    chunk_episodes: int = 50
    hidden: tuple = (256, 256)
    gail: GailConfig = GailConfig()


PRESETS = {
    "paper": Preset("mjx", 1000, 3, (0.4, 0.6, 0.8)),
    # Every method and scenario, tiny, on the CPU backend (the MJX one compiles for a minute a run
    # on CPU): the grid's code path in a few minutes. NETM's generator still runs in MJX.
    "smoke": Preset("cpu", 2, 2, (0.6,), capacity=2000, episode_length=8, warmup_steps=8, chunk_episodes=2, hidden=(16,),
                    gail=GailConfig(demo_episodes=6, num_envs=2, prefill=16, bc_steps=20, disc_hidden=(8, 8), disc_steps=1,
                                    batch_size=16, every=1, generator_capacity=200, positive_capacity=2000,
                                    prefill_max_rounds=2, fallback="ntm")),
}


def method_name(algo: str, replay: str) -> str:
    return {"uniform": "", "per": "PER-", "ntm": "NTM-", "netm": "NETM-"}[replay] + algo.upper()


def runs(preset: Preset):
    """(run name, TrainConfig) for the whole grid, in the order they run."""
    for scenario in SCENARIOS:
        env = envs.make_config(scenario, "osr", preset.backend, dynamics="kinematic", episode_length=preset.episode_length,
                               **({"success_window": 2} if preset.episode_length < 20 else {}))  # fmt: skip
        for algo in ALGOS:
            for replay in REPLAYS:
                for alpha in preset.alphas if replay == "per" else (None,):
                    rc = ReplayConfig(name=replay, capacity=preset.capacity, **({"alpha_per": alpha} if alpha else {}))
                    cfg = TrainConfig(env=env, agent=AgentConfig(algo=algo, hidden=preset.hidden), replay=rc, gail=preset.gail,
                                      episodes=preset.episodes, seeds=preset.seeds, warmup_steps=preset.warmup_steps,
                                      chunk_episodes=min(preset.chunk_episodes, preset.episodes))  # fmt: skip
                    name = f"{algo}-{replay}{f'-a{alpha}' if alpha else ''}-osr-{scenario}"
                    yield name, (algo, replay, alpha, scenario), cfg


def run_grid(preset: Preset, out: pathlib.Path, progress: bool = True, only=None) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    path = out / "table2.json"
    results = json.loads(path.read_text()) if path.is_file() else {"runs": {}}
    device = jax.devices()[0]
    for name, key, cfg in runs(preset):
        if only and not any(o in name for o in only):
            continue
        run_dir = out / name
        if name in results["runs"] and (run_dir / "summary.json").is_file():
            continue  # complete in an earlier call
        t0 = time.perf_counter()
        partial = (run_dir / "config.json").is_file() and (run_dir / "checkpoints").is_dir()  # cut on this machine
        summary = runner.train(None if partial else cfg, str(run_dir), overwrite=not partial, progress=progress, resume=partial)
        results["runs"][name] = {"key": list(key), "summary": summary, "wall_s": time.perf_counter() - t0,
                                 "card": getattr(device, "device_kind", device.platform), "config": config_io.to_dict(cfg)}  # fmt: skip
        path.write_text(json.dumps(results, indent=2))  # after every run
    return results


def best_per(results: dict, algo: str, scenario: str):
    cands = [r for r in results["runs"].values() if r["key"][:2] == [algo, "per"] and r["key"][3] == scenario]
    return max(cands, key=lambda r: r["summary"]["final_100"]["accuracy"]["mean"]) if cands else None


def table(results: dict) -> str:
    head = ("| method | " + " | ".join(f"{SCENARIOS[s]} R_c | A_c | S_c | paper R_c | A_c | S_c" for s in SCENARIOS) + " |")
    lines = [head, "|---|" + "---|" * 12]
    for algo in ALGOS:
        for replay in REPLAYS:
            cells = []
            for i, scenario in enumerate(SCENARIOS):
                r = best_per(results, algo, scenario) if replay == "per" else next(
                    (r for r in results["runs"].values() if r["key"] == [algo, replay, None, scenario]), None)
                if r is None:
                    cells += ["not run"] * 3
                else:
                    f = r["summary"]["final_100"]
                    cells += [f"{f['reward']['mean']:.0f} ± {f['reward']['std_over_seeds']:.0f}",
                              f"{100 * f['accuracy']['mean']:.2f} ± {100 * f['accuracy']['std_over_seeds']:.2f} %",
                              f"{100 * f['safe_rate']['mean']:.2f} ± {100 * f['safe_rate']['std_over_seeds']:.2f} %"]  # fmt: skip
                p = PAPER[(algo, replay)][i]
                cells += [f"{p[0]}", f"{p[1]:.2f} %", f"{p[2]:.2f} %"]
            lines.append(f"| {method_name(algo, replay)} | " + " | ".join(cells) + " |")
    sweep = ["", "PER's alpha_per sweep (final accuracy, mean over seeds):", "", "| method | scenario | alpha_per | A_c |", "|---|---|---|---|"]
    for r in results["runs"].values():
        if r["key"][1] == "per":
            sweep.append(f"| {method_name(r['key'][0], 'per')} | {r['key'][3]} | {r['key'][2]} | "
                         f"{100 * r['summary']['final_100']['accuracy']['mean']:.2f} % |")  # fmt: skip
    walls = [r["wall_s"] for r in results["runs"].values()]
    cards = sorted({r["card"] for r in results["runs"].values()})
    foot = ["", f"{len(walls)} runs, {sum(walls):.0f} s of wall-clock in all (compile included), on {', '.join(cards)}."]
    return "\n".join(lines + sweep + foot)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", choices=sorted(PRESETS), default="smoke")
    p.add_argument("--out", default="experiments/results/table2")
    p.add_argument("--only", nargs="*", help="run only the runs whose name contains one of these (e.g. sac-netm dynamic)")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    out = pathlib.Path(args.out)
    results = run_grid(PRESETS[args.preset], out, progress=not args.quiet, only=args.only)
    md = f"# Table 2, preset `{args.preset}`\n\nMade by `python -m experiments.table2 --preset {args.preset}`.\n\n" + table(results) + "\n"
    (out / "table2.md").write_text(md)
    for fig, scenario in (("figure6_scenario1.png", "static"), ("figure7_scenario2.png", "dynamic")):
        names = [n for n, r in results["runs"].items() if r["key"][3] == scenario and (r["key"][1] != "per" or r is best_per(results, r["key"][0], scenario))]
        if names:
            labels = [method_name(results["runs"][n]["key"][0], results["runs"][n]["key"][1]) for n in names]
            plotting.plot_runs([str(out / n) for n in names], str(out / fig), smooth=20, labels=labels)
    print(md)


if __name__ == "__main__":
    main()
