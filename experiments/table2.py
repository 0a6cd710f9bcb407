"""The paper's Table 2 (and Figures 6-7): 8 methods x 2 scenarios x 3 seeds, OSR, after 1000 episodes.

    python -m experiments.table2 --preset paper --lockstep --precompile --fk kernel --out DIR   # GPU, one program
    python -m experiments.table2 --preset smoke --out /tmp/table2                     # CPU, a few minutes
    python -m experiments.table2 --no-run --out DIR   # the table and figures again from table2.json (after a merge)
    python -m experiments.table2 --preset paper --lockstep --reward-set phi=0.05 --out DIR    # other OSR constants
    python -m experiments.table2 --preset paper --lockstep --dynamics physics --out DIR       # servos and substeps
    python -m experiments.table2 --preset paper --lockstep --seeds 10 --set env.obstacle_layout=through --out DIR
                                                  # ten seeds a cell, another reading (docs/readings.md)

Methods: {NTM, NETM, PER, plain} x {DDPG, SAC}; PER is run at every ``alpha_per`` of the sweep
(the paper's row is the best, by final accuracy; the sweep is shown too). Each (method, scenario)
is one ``netm_jax.host_loop.train`` call, its seeds vmapped in one jitted program (the paper's
protocol: one environment per agent, one update per step); both scenarios of a method share one
call, NETM's too, and PER's whole alpha sweep with them (groups of seeds, see :func:`runs`): 8 calls,
not 24; ``--lockstep`` puts the runs still to do in one program. Runs already complete in ``--out`` are
kept, so a grid interrupted continues where it stopped (a partly done run is resumed from its checkpoint).
Writes ``table2.md`` (ours beside the paper's values, wall-clock per run and card), ``table2.json``, and one
learning-curve figure per scenario (``figure6_scenario1.png``, ``figure7_scenario2.png``).
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
from typing import Optional

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

from experiments import harness, study_results
from netm_jax import config_io, plotting, rewards
from netm_jax.envs import DYNAMICS
from netm_jax.envs.config import FK
from netm_jax.cli import positive_int
from netm_jax.rewards import RewardConfig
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


# The PER sweep of each preset (the paper's row is the best of it).
ALPHAS = {"paper": (0.4, 0.6, 0.8), "smoke": (0.4, 0.8)}
PRESETS = harness.PRESETS


def method_name(algo: str, replay: str) -> str:
    return {"uniform": "", "per": "PER-", "ntm": "NTM-", "netm": "NETM-"}[replay] + algo.upper()


# The order the runs go in: NETM's last (the longest: its GAIL pre-fill and rounds), so that a
# cut session has the other methods of both algorithms first.
RUN_ORDER = ("uniform", "per", "ntm", "netm")


def with_sets(cfg, sets):
    """``cfg`` with ``--set`` items (``section.field=value``, netm_jax.config_io) applied; () leaves it as it is."""
    return config_io.from_dict(config_io.apply_sets(config_io.to_dict(cfg), sets)) if sets else cfg


def runs(preset: harness.Preset, alphas=ALPHAS["paper"], reward_changes=None, sets=()):
    """(run name, key, TrainConfig) for the whole grid, in the order they run: 8 programs.

    Agents that can share a program do (the protocol is latency-bound: 18 agents vmapped cost
    about what 3 do): both scenarios of a method are one run (``scenario_sweep``; NETM's groups
    each with their scenario's demonstrations and generator), and PER's alpha sweep nests inside
    it (``replay.alpha_per_sweep``: 2 scenarios x 3 alphas x 3 seeds). ``reward_changes``: OSR's
    constants over the defaults, the same for every run (``--reward-set``); ``sets``: any config fields
    over every run's (``--set``, e.g. another reading of docs/readings.md)."""
    both = tuple(SCENARIOS)
    for replay in RUN_ORDER:
        for algo in ALGOS:
            sweep = {"alpha_per_sweep": tuple(alphas)} if replay == "per" else None
            n = preset.seeds * len(both) * (len(alphas) if sweep else 1)
            cfg = preset.config(
                both[0],
                "osr",
                algo,
                replay,
                replay_changes=sweep,
                seeds=n,
                scenario_sweep=both,
                reward_changes=reward_changes,
            )
            cfg = with_sets(cfg, sets)
            yield (
                f"{algo}-{replay}{'-sweep' if sweep else ''}-osr-both",
                (algo, replay, "sweep" if sweep else None, "both"),
                cfg,
            )


def run_grid(
    preset_name: str,
    out: pathlib.Path,
    progress: bool = True,
    only=None,
    lockstep: bool = False,
    checkpoint_every=None,
    reward_changes=None,
    precompile: bool = False,
    dynamics: str = "kinematic",
    fk: Optional[str] = None,
    seeds: Optional[int] = None,
    sets=(),
) -> dict:
    """``dynamics``: the env's ("kinematic", the preset's, or "physics": servos and substeps, every run).
    ``fk``: the MJX env's kinematics implementation for the runs made now (None: the preset's; envs/config.py),
    a speed choice over the same equations, so a folder may hold runs of several (a resumed run keeps its own).
    ``seeds``: seeds a cell (None: the preset's); ``sets``: ``--set`` items over every run's config."""
    base = PRESETS[preset_name]
    preset = dataclasses.replace(base, dynamics=dynamics, fk=fk or base.fk, seeds=seeds or base.seeds)
    named = list(runs(preset, ALPHAS[preset_name], reward_changes, sets))  # a generator: read twice below
    harness.check_only([n for n, _, _ in named], only)
    return harness.run_all(
        named,
        out,
        "table2.json",
        progress,
        only,
        lockstep=lockstep,
        checkpoint_every=checkpoint_every,
        precompile=precompile,
    )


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


def _reward_constant(text: str):
    try:
        return rewards.parse_constant(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", choices=sorted(PRESETS), default="smoke")
    p.add_argument("--out", default="experiments/results/table2/kinematic")
    p.add_argument(
        "--only",
        nargs="*",
        help="run only the runs whose name contains one of these (e.g. sac-netm ddpg-per; a word matching none "
        "is refused)",
    )
    p.add_argument("--quiet", action="store_true")
    p.add_argument(
        "--no-run", action="store_true", help="train nothing: rewrite table2.md and the figures from the results file"
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="the runs still to do in one program, sharing one environment step (netm_jax.lockstep; MJX only)",
    )
    p.add_argument(
        "--precompile",
        action="store_true",
        help="with --lockstep: the program compiles in a sibling process while the runs are set up "
        "(netm_jax.precompile)",
    )
    p.add_argument(
        "--reward-set",
        type=_reward_constant,
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="OSR constants over the defaults for every run, e.g. phi=0.05 (netm_jax.rewards.RewardConfig; "
        "a folder holds one grid: its runs must have been made with the same)",
    )
    p.add_argument(
        "--dynamics",
        choices=DYNAMICS,
        default="kinematic",
        help="every run's env dynamics: kinematic (Table 2's; joints set from the IK) or physics (servos, 10 substeps "
        "a step); a folder holds one grid: its runs must have been made with the same",
    )
    p.add_argument(
        "--fk",
        choices=FK,
        help="the MJX env's IK kinematics for the runs made now (default: the preset's; "
        '"kernel": one Pallas kernel, envs/ik_kernel.py): the same equations, a speed choice',
    )
    p.add_argument(
        "--seeds", type=positive_int, metavar="N", help="seeds a cell (default: the preset's, 3 at paper, 2 at smoke)"
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="any config field over every run's, e.g. env.obstacle_layout=through (docs/readings.md); with --only "
        "for a field only some methods take (replay.pool_prior=size: --only ntm netm)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=positive_int,
        metavar="N",
        help="episodes between each new run's checkpoints (default: the preset's, 100; a run always saves at its end)",
    )
    return p


def _markdown(args, results: dict, changes: dict) -> str:
    physics = args.dynamics != "kinematic"
    fk = fk_of(results)  # named in the "Made by" line where it is not the preset's: the command then remakes these runs
    flags = (
        (f" --reward-set{reward_flags(changes)}" if changes else "")
        + (f" --dynamics {args.dynamics}" if physics else "")
        + (f" --fk {fk}" if fk not in (None, PRESETS[args.preset].fk) else "")
        + (f" --seeds {results['seeds']}" if results.get("seeds") else "")
        + "".join(f" --set {item}" for item in results.get("sets", []))
    )
    title = (", OSR with" + reward_flags(changes) if changes else "") + (
        f", {args.dynamics} dynamics" if physics else ""
    )
    md = (
        f"# Table 2, preset `{args.preset}`{title}\n\nMade by `python -m experiments.table2 --preset "
        f"{args.preset}{flags}`.\n\n" + table(results) + "\n"
    )
    return md


def _figures(results: dict, out: pathlib.Path) -> None:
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


def main(argv=None):
    p = _parser()
    args = p.parse_args(argv)
    out = pathlib.Path(args.out)
    changes = dict(args.reward_set)
    try:
        rewards.replace_constants(RewardConfig(name="osr"), changes, "--reward-set")
    except ConfigError as err:
        p.error(str(err))
    existing = study_results.read_results(out, "table2.json") if (out / "table2.json").is_file() else None
    try:
        before = reward_changes_of(existing) if existing else None  # None: no runs there yet
        made_with = dynamics_of(existing) if existing else None
    except ConfigError as err:
        p.error(f"{err} (in {out})")
    if args.no_run:
        if existing is None:
            p.error(f"--no-run: {out / 'table2.json'} does not exist (nothing to write the table from)")
        results = existing
        args.preset = harness.preset_of(results) or args.preset  # the header names the preset its runs were made at
        changes = before or {}
        args.dynamics = made_with or args.dynamics
    else:
        if args.precompile and not args.lockstep:
            p.error("--precompile compiles a lockstep program: add --lockstep")
        if args.lockstep and PRESETS[args.preset].backend != "mjx":
            p.error(
                f"--lockstep runs the MJX backend; preset {args.preset!r} uses {PRESETS[args.preset].backend!r} (use "
                "--preset paper)"
            )
        if before is not None and before != changes:
            p.error(
                f"{out} holds runs made with reward constants {before or 'at the defaults'}, and --reward-set asks for "
                f"{changes or 'the defaults'}: one folder holds one grid (use another --out)"
            )
        if made_with is not None and made_with != args.dynamics:
            p.error(
                f"{out} holds runs made with dynamics {made_with!r}, and --dynamics asks for {args.dynamics!r}: "
                "one folder holds one grid (use another --out)"
            )
        if existing and existing["runs"] and (existing.get("sets", []), existing.get("seeds")) != (args.set, args.seeds):
            p.error(
                f"{out} holds runs made with --seeds {existing.get('seeds')} and --set {existing.get('sets', [])}, and "
                f"this call asks for --seeds {args.seeds} and --set {args.set}: one folder holds one grid (use another --out)"
            )
        try:
            for _ in runs(PRESETS[args.preset], ALPHAS[args.preset], changes or None, args.set):
                pass  # every run's config with the --set items, checked before anything trains
            out.mkdir(parents=True, exist_ok=True)
            with study_results.locked_results(out / "table2.json") as saved:
                saved.update(seeds=args.seeds, sets=args.set)  # before any run: a resumed grid is checked against it
            results = run_grid(
                args.preset,
                out,
                progress=not args.quiet,
                only=args.only,
                lockstep=args.lockstep,
                checkpoint_every=args.checkpoint_every,
                reward_changes=changes or None,
                precompile=args.precompile,
                dynamics=args.dynamics,
                fk=args.fk,
                seeds=args.seeds,
                sets=args.set,
            )
        except ConfigError as err:  # run_grid's refusals before any run (a run's own errors are recorded, not raised)
            p.error(str(err))
    md = _markdown(args, results, changes)
    (out / "table2.md").write_text(md)
    _figures(results, out)
    print(md)
    study_results.exit_if_failed(results)


if __name__ == "__main__":
    main()
