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
from experiments.table2_report import (  # noqa: F401  (the table's constants and readers, re-exported)
    ALGOS,
    PAPER,
    REPLAYS,
    SCENARIOS,
    draw_figures,
    dynamics_of,
    entries,
    entry,
    fk_of,
    method_name,
    reward_changes_of,
    reward_flags,
    table,
)
from netm_jax import config_io, rewards
from netm_jax.envs import DYNAMICS
from netm_jax.envs.config import FK
from netm_jax.cli import positive_int
from netm_jax.rewards import RewardConfig
from netm_jax.validation import ConfigError

# The PER sweep of each preset (the paper's row is the best of it).
ALPHAS = {"paper": (0.4, 0.6, 0.8), "smoke": (0.4, 0.8)}
PRESETS = harness.PRESETS


# The order the runs go in: NETM's last (the longest: its GAIL pre-fill and rounds), so that a
# cut session has the other methods of both algorithms first.
RUN_ORDER = ("uniform", "per", "ntm", "netm")


def with_sets(cfg, sets):
    """``cfg`` with ``--set`` items (``section.field=value``, netm_jax.config_io) applied; () leaves it as it is."""
    return config_io.from_dict(config_io.apply_sets(config_io.to_dict(cfg), sets)) if sets else cfg


def runs(preset: harness.Preset, alphas=ALPHAS["paper"], reward_changes=None, sets=(), only=None):
    """(run name, key, TrainConfig) for the whole grid, in the order they run: 8 programs.

    Agents that can share a program do (the protocol is latency-bound: 18 agents vmapped cost
    about what 3 do): both scenarios of a method are one run (``scenario_sweep``; NETM's groups
    each with their scenario's demonstrations and generator), and PER's alpha sweep nests inside
    it (``replay.alpha_per_sweep``: 2 scenarios x 3 alphas x 3 seeds). ``reward_changes``: OSR's
    constants over the defaults, the same for every run (``--reward-set``); ``sets``: any config fields
    over the configs of the runs ``only`` selects (``--set``, e.g. another reading of docs/readings.md;
    ``--only``: every run where None), so that a field only some methods take can be set for them."""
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
            name = f"{algo}-{replay}{'-sweep' if sweep else ''}-osr-both"
            if not only or any(o in name for o in only):
                cfg = with_sets(cfg, sets)
            yield (
                name,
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
    named = list(runs(preset, ALPHAS[preset_name], reward_changes, sets, only))  # a generator: read twice below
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


def _reward_constant(text: str):
    try:
        return rewards.parse_constant(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", choices=sorted(PRESETS), default="smoke")
    p.add_argument("--out", default="experiments/results/table2/readings-default")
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
        if (
            existing
            and existing["runs"]
            and (existing.get("sets", []), existing.get("seeds")) != (args.set, args.seeds)
        ):
            p.error(
                f"{out} holds runs made with --seeds {existing.get('seeds')} and --set {existing.get('sets', [])}, and "
                f"this call asks for --seeds {args.seeds} and --set {args.set}: one folder holds one grid (use another "
                "--out)"
            )
        try:
            # Every run's config with the --set items, and --only's words, checked before anything is written.
            names = [
                n for n, _, _ in runs(PRESETS[args.preset], ALPHAS[args.preset], changes or None, args.set, args.only)
            ]
            harness.check_only(names, args.only)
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
    draw_figures(results, out)
    print(md)
    study_results.exit_if_failed(results)


if __name__ == "__main__":
    main()
