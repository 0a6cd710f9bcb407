"""What every experiment script shares: a size preset, and a set of named runs that continues
where it stopped.

A :class:`Preset` sizes the runs ("paper": the paper's protocol on MJX; "smoke": the same code
path, tiny, on the CPU backend, for tests and notebooks in CI). :func:`run_all` trains named
configs one after another through ``netm_jax.host_loop.train`` and records each in a JSON file
after it finishes; a run already complete there is skipped, and one cut (by the end of a device
session) is resumed from its checkpoint, so a long study can be run across several calls.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import sys
import time
import traceback
from typing import Iterable, Optional, Sequence, Tuple

import jax

from netm_jax import checkpoint, config_io, envs, host_loop, lockstep, lockstep_grid
from netm_jax.agents.config import AgentConfig
from netm_jax.gail.config import GailConfig
from netm_jax.replay import ReplayConfig
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError

from experiments.study_results import failures, locked_results, read_results


@dataclasses.dataclass(frozen=True)
class Preset:
    backend: str
    episodes: int
    seeds: int
    capacity: int = 1_000_000
    episode_length: int = 100
    warmup_steps: int = 1000
    chunk_episodes: int = 50
    hidden: tuple = (256, 256)
    gail: GailConfig = GailConfig()
    # The MJX kinematics for the parts that run in MJX whatever the backend (NETM's demonstrations and GAIL
    # generator): "chain" halves their compile on a CPU, "mjx" launches fewer kernels on a GPU (envs/config.py).
    fk: str = "mjx"
    # The env's dynamics (envs/config.py): Table 2 at "kinematic"; "physics" is its second grid
    # (its servos and 10 substeps a step), experiments.table2 --dynamics physics.
    dynamics: str = "kinematic"

    def config(
        self,
        scenario: str = "dynamic",
        reward: str = "osr",
        algo: str = "sac",
        replay: str = "uniform",
        episodes: Optional[int] = None,
        reward_changes: Optional[dict] = None,
        replay_changes: Optional[dict] = None,
        gail_changes: Optional[dict] = None,
        seeds: Optional[int] = None,
        scenario_sweep: tuple = (),
    ) -> TrainConfig:
        """One run of this size; ``*_changes`` set single fields (an ablation's knob);
        ``scenario_sweep``: both scenarios in the one run (groups of seeds, TrainConfig)."""
        episodes = self.episodes if episodes is None else episodes
        seeds = self.seeds if seeds is None else seeds
        short = {"success_window": 2} if self.episode_length < 20 else {}
        env = envs.make_config(
            scenario,
            reward,
            self.backend,
            dynamics=self.dynamics,
            episode_length=self.episode_length,
            fk=self.fk,
            **short,
            **(reward_changes or {}),
        )
        rc = ReplayConfig(name=replay, capacity=self.capacity, **(replay_changes or {}))
        gail = dataclasses.replace(self.gail, **(gail_changes or {}))
        return TrainConfig(
            env=env,
            agent=AgentConfig(algo=algo, hidden=self.hidden),
            replay=rc,
            gail=gail,
            episodes=episodes,
            seeds=seeds,
            warmup_steps=self.warmup_steps,
            chunk_episodes=min(self.chunk_episodes, episodes),
            scenario_sweep=scenario_sweep,
        )

    def scaled(self, episodes_ratio: float) -> int:
        """Episodes for a study the paper runs ``episodes_ratio`` times as long as Table 2."""
        return max(1, round(self.episodes * episodes_ratio))


# NETM's pipeline at a size the CPU finishes in seconds (its generator still runs in MJX).
SMOKE_GAIL = GailConfig(
    demo_episodes=6,
    num_envs=2,
    prefill=16,
    bc_steps=20,
    disc_hidden=(8, 8),
    disc_steps=1,
    batch_size=16,
    every=1,
    generator_capacity=200,
    positive_capacity=2000,
    prefill_max_rounds=2,
    fallback="ntm",
)

PRESETS = {
    "paper": Preset("mjx", 1000, 3),
    # The MJX backend compiles for a minute a run on CPU; the CPU backend runs the same learner.
    "smoke": Preset(
        "cpu",
        2,
        2,
        capacity=2000,
        episode_length=8,
        warmup_steps=8,
        chunk_episodes=2,
        hidden=(16,),
        gail=SMOKE_GAIL,
        fk="chain",
    ),
}


def preset_of(results: dict) -> Optional[str]:
    """The preset whose size (episodes, backend) the results' runs were made at; None if none or mixed."""
    sizes = {
        (r["config"]["env"]["backend"], r["config"]["episodes"])
        for r in results["runs"].values()
        if "env" in r.get("config", {})
    }
    found = {name for name, p in PRESETS.items() if (p.backend, p.episodes) in sizes}
    return found.pop() if len(found) == 1 else None


def card() -> str:
    device = jax.devices()[0]
    if device.platform == "cpu":  # XLA names a CPU "cpu"; the core count is what sizes its runs
        return f"cpu ({os.cpu_count()} cores)"
    return getattr(device, "device_kind", device.platform)


# What a merge leaves behind: resumable state, not results (checkpoints were over the 16 MiB a device file may return).


def check_only(names: Sequence[str], only: Optional[Sequence[str]]) -> None:
    """``--only``'s words each match a run's name (a typo would otherwise train nothing and write an
    empty table)."""
    unmatched = [o for o in only or () if not any(o in n for n in names)]
    if unmatched:
        raise ConfigError(f"--only {' '.join(map(repr, unmatched))} matches none of the runs: {', '.join(names)}")


def run_all(
    named: Iterable[Tuple[str, list, TrainConfig]],
    out: pathlib.Path,
    results_name: str,
    progress: bool = True,
    only: Optional[Sequence[str]] = None,
    lockstep: bool = False,
    checkpoint_every: Optional[int] = None,
    precompile: bool = False,
) -> dict:
    """Train each ``(name, key, config)`` into ``out/name``; the results file ``out/results_name``
    holds, per name, its key, summary, wall-clock, card and config, and is updated after every
    run. ``only``: run just the names containing one of these substrings. Returns the results
    file as it stands at the end, runs of other processes sharing ``out`` included.

    A run that raises (a GAIL pre-fill short of its target, say) is recorded under ``failed`` with
    its error, and the grid goes on with the next run: one job's time should not be lost to
    one run. It is tried again by the next call; :func:`failures` lists what is still failed.

    ``lockstep``: the runs still to do train together, their agents in one program
    (``lockstep_grid.train_lockstep``: one environment step for all), then any left (a failed one, one
    that cannot share the program) one by one. A group's entries share its wall-clock
    (``shared_with``), which :func:`wall_clock_line` counts once. ``precompile``: the group's
    program compiles in a sibling process meanwhile (``lockstep_grid.train_lockstep(precompile=True)``).

    ``checkpoint_every``: each new run's episodes between checkpoints (None: its config's). A run
    always saves at its end. A study kept for its results keeps only complete runs, so there the checkpoints
    along the way buy nothing, and for the paper's grid each costs 2.4-4.6 s."""
    if checkpoint_every is not None:
        named = [(n, k, c.replace(checkpoint_every=checkpoint_every)) for n, k, c in named]
    out.mkdir(parents=True, exist_ok=True)
    path = out / results_name
    todo = [
        (n, k, c)
        for n, k, c in named
        if not (only and not any(o in n for o in only)) and not _complete(out, results_name, n)
    ]
    if lockstep:
        failed_before = failures(read_results(out, results_name))
        group = [(n, k, c) for n, k, c in todo if n not in failed_before]
        if len(group) > 1 and _run_lockstep(group, out, path, progress, precompile):
            todo = [t for t in todo if t not in group]
    for name, key, cfg in todo:
        run_dir = out / name
        if _complete(out, results_name, name):
            continue  # complete in an earlier call
        t0 = time.perf_counter()
        partial = _partial(run_dir)
        try:
            summary = host_loop.train(
                None if partial else cfg, str(run_dir), overwrite=not partial, progress=progress, resume=partial
            )
        except Exception as e:  # recorded and reported; the next run still gets its turn
            traceback.print_exc()
            print(f"{name}: failed ({type(e).__name__}: {e}); going on with the next run", file=sys.stderr)
            with locked_results(path) as results:
                results.setdefault("failed", {})[name] = {
                    "error": f"{type(e).__name__}: {e}",
                    "card": card(),
                    "wall_s": time.perf_counter() - t0,
                }
            continue
        with locked_results(path) as results:
            results.get("failed", {}).pop(name, None)
            results["runs"][name] = _entry(key, summary, time.perf_counter() - t0, cfg)
        if summary.get("interrupted"):  # a signal asked the study to stop: the runs after this one wait too
            print(f"{name}: stopped ({summary['interrupted']}); the next call continues it", file=sys.stderr)
            break
    return read_results(out, results_name)


def _entry(key, summary: dict, wall: float, cfg: TrainConfig, **extra) -> dict:
    """A run's line in the results file; its wall-clock includes earlier calls' (a resumed run)."""
    entry = {
        "key": list(key),
        "summary": summary,
        "wall_s": wall + (summary.get("wall_s_earlier") or 0.0),
        "card": card(),
        "config": config_io.to_dict(cfg),
        **extra,
    }
    if summary.get("wall_s_earlier", 0.0) is None:
        entry["wall_note"] = "resumed from a checkpoint older than the wall-clock record: the last call's time only"
    return entry


def _complete(out: pathlib.Path, results_name: str, name: str) -> bool:
    """Recorded, its folder there, and not stopped by a signal (a stopped run is recorded so that its table can
    show what it ran, flagged; the next call continues it from its checkpoint, or trains it again without one)."""
    entry = read_results(out, results_name)["runs"].get(name)
    return entry is not None and not entry["summary"].get("interrupted") and (out / name / "summary.json").is_file()


def _partial(run_dir: pathlib.Path) -> bool:
    """A run cut short on this machine: a checkpoint to continue from (a folder without one starts again)."""
    return (run_dir / "config.json").is_file() and bool(checkpoint.steps(run_dir))


def _run_lockstep(group, out: pathlib.Path, path: pathlib.Path, progress: bool, precompile: bool = False) -> bool:
    """Train ``group``'s runs in one program; record each. False when they cannot share one (the
    caller then runs them one by one); a run that raises marks every run of the group failed, so
    the next call runs them alone, where each error is its own."""
    names = [n for n, _, _ in group]
    dirs = [out / n for n in names]
    resume = [_partial(d) for d in dirs]
    configs = [None if r else c for (_, _, c), r in zip(group, resume)]
    try:
        lockstep.check_trainable_together([c for _, _, c in group])
    except ConfigError as e:
        print(f"lockstep: these runs cannot share one program ({e}); running them one by one", file=sys.stderr)
        return False
    t0 = time.perf_counter()
    print(f"lockstep: {len(names)} runs in one program: {', '.join(names)}", file=sys.stderr)
    try:
        summaries = lockstep_grid.train_lockstep(
            configs, [str(d) for d in dirs], resume, overwrite=True, progress=progress, precompile=precompile
        )
    except Exception as e:  # recorded; the next call runs them alone
        traceback.print_exc()
        with locked_results(path) as results:
            for n in names:
                results.setdefault("failed", {})[n] = {
                    "error": f"{type(e).__name__} (in lockstep with {len(names) - 1} others): {e}",
                    "card": card(),
                    "wall_s": time.perf_counter() - t0,
                }
        return True
    wall = time.perf_counter() - t0
    with locked_results(path) as results:
        for (name, key, cfg), summary in zip(group, summaries):
            results.get("failed", {}).pop(name, None)
            results["runs"][name] = _entry(key, summary, wall, cfg, shared_with=names)
    return True
