"""The paper's Figures 8, 9 and 10: NETM-SAC in scenario 2 (dynamic target, dynamic obstacles).

    python -m experiments.figures --preset paper --seeds 10 --out experiments/results/figures_8_to_10   # GPU
    python -m experiments.figures --preset paper --only osr ...                       # one call's share: OSR + Figure 8
    python -m experiments.figures --preset smoke --out /tmp/figures                   # CPU, a minute

Three runs, one after another (each continues where an earlier call stopped, see experiments/harness.py):

- ``netm-sac-osr-dynamic`` and ``netm-sac-gsr-dynamic``: 2000 episodes (twice Table 2's length),
  3 seeds: **Figure 9** (OSR vs GSR learning curves) and the count of episodes with any collision
  (the paper: 3 for GSR vs 170 for OSR "after 2000 episodes"; we count them over the 2000
  training episodes and over 100 greedy episodes of the final agents, the two readings).
- ``netm-sac-osr-dynamic-3000``: a copy of the OSR run, continued from its 2000-episode checkpoint
  to 3000 (equal to a straight 3000-episode run; no NETM schedule depends on the length):
  **Figure 8**, the share of high-reward batch slots (expert + success pools) over training.
- **Figure 10**: greedy episodes of the two 2000-episode runs' final agents; three pairs, one
  episode of each reward, with safe rate 100 % and the closest accuracies (the paper shows paths
  at 83 % accuracy and 100 % safe rate), drawn as end-effector and target paths in 3D.

Writes ``figures.json`` (runs, counts, the chosen episodes), ``figures.md``, ``figure8.png``,
``figure9.png``, ``figure10.png`` and ``figure10_paths.npz`` (the plotted paths, pair by pair).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import pathlib
import shutil
import time
from typing import Optional

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

import numpy as np

from experiments import harness, study_results
from netm_jax import checkpoint, config_io, evaluate, host_loop, plotting
from netm_jax.cli import positive_int
from netm_jax.logger import read_metrics

PAPER = {
    "collision_episodes": {"gsr": 3, "osr": 170},
    "figure10": {"accuracy": 0.83, "safe_rate": 1.0},
    "figure8_share": {"0-500": (0.2, 0.3), "500-2000": (0.5, 0.6), "2000+": 0.6},
}
REWARDS = ("osr", "gsr")
FIG8 = "netm-sac-osr-dynamic-3000"


def run_name(reward: str) -> str:
    return f"netm-sac-{reward}-dynamic"


def fig9_runs(preset: harness.Preset):
    for reward in REWARDS:
        yield (
            run_name(reward),
            ("sac", "netm", reward, "dynamic"),
            preset.config("dynamic", reward, "sac", "netm", episodes=preset.scaled(2)),
        )


def extend_fig8(preset: harness.Preset, out: pathlib.Path, results: dict, progress: bool) -> None:
    """Figure 8's run: the OSR run's folder copied and continued to 3x Table 2's length from its last
    checkpoint; where it has none (a merged run, or one from another machine), its config trained again
    at that length from episode 0 (the same seeds: the same first episodes)."""
    target, src, dst = preset.scaled(3), out / run_name("osr"), out / FIG8
    if FIG8 in results["runs"] and (dst / "summary.json").is_file():
        return
    if not (src / "summary.json").is_file():
        return  # Figure 9's OSR run first
    t0 = time.perf_counter()
    if checkpoint.steps(dst) or (checkpoint.steps(src) and not (dst / "config.json").is_file()):
        if not (dst / "config.json").is_file():
            shutil.copytree(src, dst, dirs_exist_ok=True)
            (dst / "summary.json").unlink(missing_ok=True)
        summary = host_loop.train(None, str(dst), progress=progress, resume=True, episodes=target)
    else:
        config = config_io.read_run_config(src).replace(episodes=target)
        summary = host_loop.train(config, str(dst), overwrite=True, progress=progress)
    results["runs"][FIG8] = {
        "key": ["sac", "netm", "osr", "dynamic"],
        "summary": summary,
        "wall_s": time.perf_counter() - t0,
        "card": harness.card(),
        "config": json.loads((dst / "config.json").read_text()),
        "continued_from": run_name("osr"),
    }


def collision_counts(out: pathlib.Path, eval_final: dict) -> dict:
    """Episodes with any collision, per seed: over training, and over the greedy episodes."""
    counts = {}
    for reward in REWARDS:
        safe = read_metrics(out / run_name(reward))["safe_rate"]
        train = (safe < 1.0).sum(axis=1)
        greedy = (eval_final[reward]["safe_rate"] < 1.0).sum(axis=1)
        counts[reward] = {
            "training": train.tolist(),
            "training_mean": float(train.mean()),
            "training_episodes": int(safe.shape[1]),
            "greedy": greedy.tolist(),
            "greedy_mean": float(greedy.mean()),
            "greedy_episodes": int(eval_final[reward]["safe_rate"].shape[1]),
        }
    return counts


def choose_pairs(final: dict, n_pairs: int = 3):
    """``n_pairs`` (OSR episode, GSR episode) index pairs (seed, episode), each episode used once:
    both collision-free, accuracies as close as possible, higher accuracy first on ties."""
    cands = {}
    for reward in REWARDS:
        acc, safe = final[reward]["accuracy"], final[reward]["safe_rate"]
        ok = np.argwhere(safe >= 1.0)
        if not len(ok):  # no collision-free episode: fall back to the safest ones
            ok = np.argwhere(safe >= safe.max())
        cands[reward] = [(int(s), int(e), float(acc[s, e])) for s, e in ok]
    pairs = sorted(
        itertools.product(cands["osr"], cands["gsr"]),
        key=lambda p: (round(abs(p[0][2] - p[1][2]), 6), -(p[0][2] + p[1][2])),
    )
    chosen, used = [], set()
    for o, g in pairs:
        if ("osr", o[:2]) in used or ("gsr", g[:2]) in used:
            continue
        chosen.append(
            {
                "osr": {"seed": o[0], "episode": o[1], "accuracy": o[2]},
                "gsr": {"seed": g[0], "episode": g[1], "accuracy": g[2]},
            }
        )
        used |= {("osr", o[:2]), ("gsr", g[:2])}
        if len(chosen) == n_pairs:
            break
    return chosen


def plot_fig8(run_dir: pathlib.Path, path: pathlib.Path, smooth: int):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = read_metrics(run_dir)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, keys, title in (
        (axes[0], ("high_reward_share",), "share of batch slots from M_e + success pool"),
        (axes[1], ("alpha_expert", "alpha_success", "alpha_failure"), "pool weights alpha"),
    ):
        for k in keys:
            plotting.band(ax, m[k], smooth, k)
        ax.set_title(title)
        ax.set_xlabel("episode")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


PATHS = "figure10_paths.npz"  # the chosen episodes' paths, per reward: f"{reward}_{key}" (pair, T, ...)
PATH_KEYS = ("ee_pos", "target_pos", "obstacle_pos")


def saved_evaluation(out: pathlib.Path, results: dict):
    """(traj, pairs) for :func:`plot_fig10` from a saved evaluation (figures.json's
    ``figure10_pairs`` and ``figure10_paths.npz``), or None when there is none: pair j's paths sit
    at "seed" 0, "episode" j of the arrays."""
    if not ({"collision_episodes", "figure10_pairs"} <= results.keys() and (out / PATHS).is_file()):
        return None
    with np.load(out / PATHS) as z:
        traj = {r: {k: z[f"{r}_{k}"][None] for k in PATH_KEYS} for r in REWARDS}
    pairs = [{r: {**p[r], "seed": 0, "episode": j} for r in REWARDS} for j, p in enumerate(results["figure10_pairs"])]
    return traj, pairs


def plot_fig10(traj: dict, pairs: list, path: pathlib.Path):
    import matplotlib

    from netm_jax.plotting import path_panel

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(5 * max(1, len(pairs)), 9))
    for row, reward in enumerate(REWARDS):
        for col, pair in enumerate(pairs):
            s, e = pair[reward]["seed"], pair[reward]["episode"]
            ax = fig.add_subplot(2, max(1, len(pairs)), row * max(1, len(pairs)) + col + 1, projection="3d")
            title = f"{reward.upper()}-SAC: accuracy {100 * pair[reward]['accuracy']:.0f} %, safe 100 %"
            t = traj[reward]
            path_panel(ax, t["ee_pos"][s, e], t["target_pos"][s, e], t["obstacle_pos"][s, e], title, row == col == 0)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


FIG8_WINDOWS = (("0-500", 0, 500), ("500-2000", 500, 2000), ("2000+", 2000, None))


def fig8_shares(run_dir: pathlib.Path) -> dict:
    """Figure 8 in numbers: the mean share of high-reward batch slots (M_e + success pool) in the
    paper's three stretches of training, per seed and over seeds."""
    share = read_metrics(run_dir)["high_reward_share"]  # (seeds, episodes)
    out = {}
    for label, lo, hi in FIG8_WINDOWS:
        w = share[:, lo:hi]
        if w.shape[1]:
            out[label] = {
                "per_seed": np.nanmean(w, axis=1).tolist(),
                "mean": float(np.nanmean(w)),
                "std_over_seeds": float(np.nanmean(w, axis=1).std()),
            }
    return out


def fig8_lines(shares: dict) -> list:
    lines = [
        "",
        "Figure 8: share of batch slots from M_e + the success pool (mean over episodes and seeds ± std over seeds):",
        "",
        "| episodes | ours | paper (read off its Figure 8) |",
        "|---|---|---|",
    ]
    for label, v in shares.items():
        paper = PAPER["figure8_share"][label]
        paper = (
            f"{100 * paper[0]:.0f}-{100 * paper[1]:.0f} %" if isinstance(paper, tuple) else f"about {100 * paper:.0f} %"
        )
        lines.append(f"| {label} | {100 * v['mean']:.1f} ± {100 * v['std_over_seeds']:.1f} % | {paper} |")
    return lines


def report(results: dict, counts: Optional[dict], pairs: Optional[list], preset: str) -> str:
    seeds = sorted({r["config"]["seeds"] for r in results["runs"].values() if "config" in r})
    flag = f" --seeds {seeds[0]}" if len(seeds) == 1 and seeds[0] != harness.PRESETS[preset].seeds else ""
    lines = [
        f"# Figures 8-10, preset `{preset}`",
        "",
        f"Made by `python -m experiments.figures --preset {preset}{flag}`.",
        "",
        "| run | episodes | accuracy (last 100) | safe rate | reward |",
        "|---|---|---|---|---|",
    ]
    for name, r in results["runs"].items():
        acc, sacc = study_results.final(r, "accuracy")
        safe, ssafe = study_results.final(r, "safe_rate")
        rew, srew = study_results.final(r, "reward")
        lines.append(
            f"| {name} | {r['summary']['episodes']} | {100 * acc:.2f} ± {100 * sacc:.2f} % | {100 * safe:.2f} ± "
            f"{100 * ssafe:.2f} % | {rew:.0f} ± {srew:.0f} |"
        )
    if "figure8_share" in results:
        lines += fig8_lines(results["figure8_share"])
    if counts is None:  # Figure 9's GSR run is not in yet
        done = sorted(results["runs"])
        lines += [
            "",
            f"Figures 9 and 10 wait for both 2000-episode runs ({', '.join(map(run_name, REWARDS))}); done: "
            f"{', '.join(done)}.",
        ]
        lines += study_results.footer(results)
        return "\n".join(lines) + "\n"
    lines += [
        "",
        "Episodes with any collision (per seed; paper, after 2000 episodes: GSR 3, OSR 170):",
        "",
        "| reward | over training | mean | over greedy episodes after training | mean |",
        "|---|---|---|---|---|",
    ]
    for reward, c in counts.items():
        lines.append(
            f"| {reward.upper()} | {c['training']} of {c['training_episodes']} | {c['training_mean']:.1f} | "
            f"{c['greedy']} of {c['greedy_episodes']} | {c['greedy_mean']:.1f} |"
        )
    lines += ["", "Figure 10's episodes (seed, episode, accuracy; all collision-free unless none was):", ""]
    for p in pairs:
        lines.append(
            f"- OSR seed {p['osr']['seed']} ep {p['osr']['episode']} {100 * p['osr']['accuracy']:.0f} % | "
            f"GSR seed {p['gsr']['seed']} ep {p['gsr']['episode']} {100 * p['gsr']['accuracy']:.0f} %"
        )
    lines += study_results.footer(results)
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", choices=sorted(harness.PRESETS), default="smoke")
    p.add_argument("--out", default="experiments/results/figures_8_to_10")
    p.add_argument(
        "--eval-episodes", type=int, default=100, help="greedy episodes per seed for the counts and Figure 10"
    )
    p.add_argument(
        "--only", choices=REWARDS, help="train only this reward's runs (osr: Figure 9's OSR run and Figure 8's)"
    )
    p.add_argument("--seeds", type=positive_int, metavar="N", help="seeds a run (default: the preset's)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument(
        "--no-run", action="store_true", help="train nothing: rewrite the figures and figures.md from figures.json"
    )
    args = p.parse_args(argv)
    preset, out = harness.PRESETS[args.preset], pathlib.Path(args.out)
    if args.seeds:
        preset = dataclasses.replace(preset, seeds=args.seeds)
    if args.no_run:
        if not (out / "figures.json").is_file():
            p.error(f"--no-run: {out / 'figures.json'} does not exist (nothing to draw from)")
        results = study_results.read_results(out, "figures.json")
        sizes = {r["config"]["env"]["backend"] for r in results["runs"].values() if "env" in r.get("config", {})}
        args.preset = "paper" if sizes == {"mjx"} else args.preset  # the header names the size its runs were made at
        preset = harness.PRESETS[args.preset]
    else:
        results = harness.run_all(
            fig9_runs(preset), out, "figures.json", progress=not args.quiet, only=[args.only] if args.only else None
        )
        if args.only in (None, "osr"):
            extend_fig8(preset, out, results, progress=not args.quiet)
    smooth = max(1, min(20, preset.episodes // 5))
    if FIG8 in results["runs"]:
        plot_fig8(out / FIG8, out / "figure8.png", smooth)
        results["figure8_share"] = fig8_shares(out / FIG8)
    (out / "figures.json").write_text(json.dumps(results, indent=2))
    if not all(run_name(r) in results["runs"] for r in REWARDS):
        md = report(results, None, None, args.preset)
        (out / "figures.md").write_text(md)
        print(md)
        study_results.exit_if_failed(results)
        return
    plotting.plot_runs(
        [str(out / run_name(r)) for r in REWARDS],
        str(out / "figure9.png"),
        smooth=smooth,
        labels=["OSR-NETM-SAC", "GSR-NETM-SAC"],
    )
    saved = saved_evaluation(out, results) if args.no_run else None
    if saved is not None:  # committed runs keep no agents: the greedy episodes' counts and paths as they were saved
        counts, pairs = results["collision_episodes"], results["figure10_pairs"]
        plot_fig10(*saved, out / "figure10.png")
    else:
        missing = [r for r in REWARDS if not (out / run_name(r) / "agent.msgpack").is_file()]
        if missing:
            raise SystemExit(
                "figures: the greedy episodes of Figures 9-10 need the runs' agents, and "
                f"{', '.join(run_name(r) for r in missing)} "
                f"has none in {out} (merged runs keep none); nor does figures.json hold a saved evaluation with "
                "figure10_paths.npz"
            )
        final, traj = {}, {}
        for reward in REWARDS:
            _, final[reward], traj[reward] = evaluate.rollouts(
                str(out / run_name(reward)), args.eval_episodes, keep_path=True
            )
        counts = collision_counts(out, final)
        pairs = choose_pairs(final)
        plot_fig10(traj, pairs, out / "figure10.png")
        np.savez_compressed(
            out / PATHS,
            **{
                f"{r}_{k}": np.stack([traj[r][k][q[r]["seed"], q[r]["episode"]] for q in pairs])
                for r in REWARDS
                for k in PATH_KEYS
            },
        )
    results.update(collision_episodes=counts, figure10_pairs=pairs, paper=PAPER)
    (out / "figures.json").write_text(json.dumps(results, indent=2))
    md = report(results, counts, pairs, args.preset)
    (out / "figures.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
