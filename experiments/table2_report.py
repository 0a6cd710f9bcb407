"""Table 2's report: the paper's values, reading a grid's results back (its cells, the constants its runs were made
with), the table beside the paper's, and Figures 6-7. ``experiments.table2`` runs the grid; this reads it."""

from __future__ import annotations

import pathlib
from typing import Optional

from experiments import study_results
from netm_jax import plotting, rewards
from netm_jax.validation import ConfigError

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


def method_name(algo: str, replay: str) -> str:
    return {"uniform": "", "per": "PER-", "ntm": "NTM-", "netm": "NETM-"}[replay] + algo.upper()


def reward_changes_of(results: dict) -> Optional[dict]:
    """The OSR constants the results' runs were made with, where they differ from the defaults;
    None without runs (every run's the same, or a ConfigError: a folder of one grid holds one reward)."""
    seen = {
        name: rewards.changed_constants(r["config"]["env"]["reward"])
        for name, r in results["runs"].items()
        if "config" in r
    }
    if len({tuple(sorted(c.items())) for c in seen.values()}) > 1:
        raise ConfigError(f"the runs' reward constants differ: {seen}")
    return next(iter(seen.values()), None)


def _env_values(results: dict, field: str, default: str) -> set:
    """The values of env config ``field`` over the results' runs (``default`` where a saved config predates it)."""
    return {r["config"]["env"].get(field, default) for r in results["runs"].values() if "env" in r.get("config", {})}


def dynamics_of(results: dict) -> Optional[str]:
    """The env dynamics the results' runs were made with; None without runs (a ConfigError where
    they differ: a folder holds one grid)."""
    seen = _env_values(results, "dynamics", "physics")
    if len(seen) > 1:
        raise ConfigError(f"the runs' env dynamics differ: {sorted(seen)}")
    return next(iter(seen), None)


def fk_of(results: dict) -> Optional[str]:
    """The MJX env's kinematics implementation the results' runs were made with, where one is
    common to all; None without runs or where they differ (allowed: the same equations, a speed
    choice, so a grid resumed with another --fk is still one grid)."""
    seen = _env_values(results, "fk", "mjx")
    return next(iter(seen)) if len(seen) == 1 else None


def reward_flags(changes: dict) -> str:
    return "".join(f" {k}={v:g}" for k, v in sorted(changes.items()))


def entries(results: dict):
    """One entry per (algorithm, replay, alpha, scenario): a run, or one group of a sweep run."""
    for name, r in results["runs"].items():
        algo, replay = r["key"][:2]
        for g in r["summary"].get("groups") or [
            {"scenario": r["key"][3], "final_100": r["summary"]["final_100"], "seeds": None}
        ]:
            yield {
                "key": [algo, replay, g.get("alpha_per"), g["scenario"]],
                "final_100": g["final_100"],
                "run": name,
                "seeds": g["seeds"],
            }


def entry(results: dict, algo: str, replay: str, scenario: str):
    """The table's cell source: the run (group) of this method and scenario; PER's best alpha."""
    cands = [e for e in entries(results) if e["key"][:2] == [algo, replay] and e["key"][3] == scenario]
    return max(cands, key=lambda e: e["final_100"]["accuracy"]["mean"]) if cands else None


def table(results: dict) -> str:
    head = (
        "| method | " + " | ".join(f"{SCENARIOS[s]} R_c | A_c | S_c | paper R_c | A_c | S_c" for s in SCENARIOS) + " |"
    )
    lines = [head, "|---|" + "---|" * 12]
    for algo in ALGOS:
        for replay in REPLAYS:
            cells = []
            for i, scenario in enumerate(SCENARIOS):
                e = entry(results, algo, replay, scenario)
                if e is None:
                    cells += ["not run"] * 3
                else:
                    f = e["final_100"]
                    cells += [
                        f"{f['reward']['mean']:.0f} ± {f['reward']['std_over_seeds']:.0f}",
                        f"{100 * f['accuracy']['mean']:.2f} ± {100 * f['accuracy']['std_over_seeds']:.2f} %",
                        f"{100 * f['safe_rate']['mean']:.2f} ± {100 * f['safe_rate']['std_over_seeds']:.2f} %",
                    ]
                p = PAPER[(algo, replay)][i]
                cells += [f"{p[0]}", f"{p[1]:.2f} %", f"{p[2]:.2f} %"]
            lines.append(f"| {method_name(algo, replay)} | " + " | ".join(cells) + " |")
    sweep = [
        "",
        "PER's alpha_per sweep (final accuracy, mean over seeds):",
        "",
        "| method | scenario | alpha_per | A_c |",
        "|---|---|---|---|",
    ]
    for e in entries(results):
        if e["key"][1] == "per":
            sweep.append(
                f"| {method_name(e['key'][0], 'per')} | {e['key'][3]} | {e['key'][2]} | "
                f"{100 * e['final_100']['accuracy']['mean']:.2f} % |"
            )
    foot = study_results.footer(results)
    return "\n".join(lines + sweep + foot)


def draw_figures(results: dict, out: pathlib.Path) -> None:
    """Figures 6 and 7: each scenario's learning curves, one per method (PER's best alpha)."""
    for fig, scenario in (("figure6_scenario1.png", "static"), ("figure7_scenario2.png", "dynamic")):
        curves = []  # (run, label, seed range): a sweep run's curve is its group's (PER: the best alpha's)
        for algo in ALGOS:
            for replay in REPLAYS:
                e = entry(results, algo, replay, scenario)
                if e is not None:
                    alpha = f" (alpha {e['key'][2]})" if replay == "per" else ""
                    curves.append(
                        (e["run"], method_name(algo, replay) + alpha, tuple(e["seeds"]) if e["seeds"] else None)
                    )
        if curves:
            plotting.plot_runs(
                [str(out / n) for n, _, _ in curves],
                str(out / fig),
                smooth=20,
                labels=[c[1] for c in curves],
                seed_ranges=[c[2] for c in curves],
            )
