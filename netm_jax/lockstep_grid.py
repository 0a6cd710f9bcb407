"""The host loop of several runs in one lockstep program: one run folder each, one program for all.

    summaries = lockstep_grid.train_lockstep([cfg_a, cfg_b], ["runs/a", "runs/b"], resume=[False, False])

Each run's folder is written exactly as :func:`netm_jax.host_loop.train` writes it (both drive the same
:class:`netm_jax.run_folder.RunFolder`); the runs' agents step one environment together
(:mod:`netm_jax.lockstep`). NETM runs fill M_e first, each alone, and get their GAIL rounds between
blocks of episodes. With ``precompile=True`` the programs compile in sibling processes from the start
(:mod:`netm_jax.precompile`).
"""

from __future__ import annotations

import pathlib
import sys
import time
from typing import Optional, Sequence

import numpy as np

from netm_jax import checkpoint, config_io, lockstep
from netm_jax.chunks import block_length, next_chunk, run_blocks
from netm_jax.gail.rounds import gail_every, gail_rounds_program, on_state, prefill_expert_pool
from netm_jax.host_loop import Interrupted, stop_on_signals
from netm_jax.learner import make_learner
from netm_jax.precompile import Precompile, calling_compiled, wrapper
from netm_jax.run_folder import NonFiniteError, RunFolder, folder_parts_line
from netm_jax.run_folder_checks import check_run_dir, check_stops
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError


def _stderr(line: str) -> None:
    print(line, file=sys.stderr)


def lockstep_gail_schedule(configs, pipelines):
    """(every, refreshing runs) of runs in one program: the learner episodes between GAIL rounds
    (0: none) and the indices of the runs that get a round after each block. NETM runs with
    ``gail.every > 0`` must share it; one with ``every = 0`` has its pre-fill and no more rounds,
    as in a program of its own; the other runs have none."""
    everys = [gail_every(c, p) for c, p in zip(configs, pipelines)]
    if len(set(everys) - {0}) > 1:
        raise ConfigError(
            f"train_lockstep: the NETM runs' gail.every differ ({sorted(set(everys) - {0})}); "
            "their GAIL rounds share one schedule"
        )
    return max(everys, default=0), {i for i, e in enumerate(everys) if e > 0}


def _start_precompile(configs, outs, resume, done: int) -> dict:
    """Siblings, each started now: "chunk", the runs' program for their first call's episodes, and for each
    NETM run i ("init", i), its init (the generator's behaviour cloning) and ("round", i), its GAIL round.
    Empty where a run's config cannot be read yet (its folder's own error comes next, from RunFolder)."""
    try:
        cfgs = [config_io.read_run_config(o) if r else c for c, o, r in zip(configs, outs, resume)]
    except ConfigError:
        return {}
    if any(c is None for c in cfgs):
        return {}
    # A NETM run has a pipeline unless its demonstrations fail (then its state has no GAIL part and
    # calling_compiled falls back to the jitted program): the schedule reads only which runs have one.
    every, _ = lockstep_gail_schedule(cfgs, [object() if c.replay.name == "netm" else None for c in cfgs])
    siblings = {"chunk": Precompile(cfgs, "chunk", n_episodes=block_length(next_chunk(cfgs[0], every, done), every))}
    for i, c in enumerate(cfgs):
        if c.replay.name == "netm":
            siblings["init", i] = Precompile(cfgs, "init", run=i)
            siblings["round", i] = Precompile(cfgs, "round", run=i)
    return siblings


def _common_checkpoint(outs, resume) -> Optional[int]:
    """The latest episode every resumed run holds a checkpoint at (0: from the start), None without a resume."""
    if not any(resume):
        return None
    held = [set(checkpoint.steps(pathlib.Path(o))) if r else {0} for o, r in zip(outs, resume)]
    return max(set.intersection(*[h | {0} for h in held]))


def _open_folders(folders: list, configs, outs, resume, overwrite, stop_after, at, siblings, log) -> list:
    """Each run's folder, appended to ``folders`` in order as it opens (so a later refusal still closes the
    earlier ones); returns each one's set-up seconds."""
    setup_s = []
    for i, (c, o, r) in enumerate(zip(configs, outs, resume)):
        t0 = time.perf_counter()
        folders.append(
            RunFolder(
                c,
                o,
                overwrite,
                r,
                devices=1,
                progress=False,
                stop_after=stop_after,
                resume_at=at if r else None,
                wrap_init=wrapper(siblings.get(("init", i)), log),
            )
        )
        setup_s.append(time.perf_counter() - t0)
    return setup_s


def _print_setup(outs, folders, setup_s, t_setup: float, t_prefill: float) -> None:
    """Where the time before the first chunk went: each run folder's set-up, the learners and program, the pre-fill."""
    runs = ", ".join(f"{pathlib.Path(o).name} {t:.1f}" for o, t in zip(outs, setup_s))
    _stderr(
        f"lockstep: setup {t_prefill - t_setup:.1f} s (run folders: {runs}; learners and program "
        f"{t_prefill - t_setup - sum(setup_s):.1f}), GAIL pre-fill {time.perf_counter() - t_prefill:.1f} s"
    )
    for o, f in zip(outs, folders):  # a NETM folder's set-up is most of the line's
        if f.pipeline is not None:
            _stderr(folder_parts_line(pathlib.Path(o).name, f.setup_parts))


def _use_chunk_sibling(episodes, sibling, first: int, log):
    """The first call's program from the chunk sibling where it was compiled for its episodes, else ``episodes``."""
    if sibling.static != (first,):
        sibling.close()  # it would only take cores from the training
        _stderr(
            f"precompile: its program is for {sibling.static[0]} episodes a call, this run's first is another: not used"
        )
        return episodes
    try:
        sibling.get()
        return calling_compiled(episodes, sibling, log=log, label="precompile")
    except RuntimeError as e:  # the sibling failed: compile here, as without it
        _stderr(f"{e}; the program compiles here instead")
        return episodes


def _step_grid(folders, cfgs, episodes, all_rounds, tss, every: int, progress: bool) -> None:
    """The chunks from the runs' common episode to the end, each handed to every run's folder."""
    done, total = folders[0].done, cfgs[0].episodes
    start, agents, t_last = done, sum(c.seeds * c.num_envs for c in cfgs), time.perf_counter()
    while done < total:
        n = next_chunk(cfgs[0], every, done)
        tss, per_run = run_blocks(episodes, all_rounds, tss, n, every)
        done += n
        stops = [f.on_chunk(done, n, ts, m) for f, ts, m in zip(folders, tss, per_run)]
        if progress:
            now = time.perf_counter()
            accs = " ".join(f"{100 * float(np.mean(m['accuracy'])):.0f}" for m in per_run)
            first_chunk = f" | first chunk {now - t_last:.1f} s, compile included" if done - n == start else ""
            _stderr(
                f"lockstep: episode {done}/{total} | {n * cfgs[0].env.episode_length * agents / (now - t_last):,.0f} "
                "steps/s "
                f"| {len(cfgs)} runs, {agents} agents | acc % by run: {accs}{first_chunk}"
            )
            t_last = now
        if any(stops):
            for f, ts in zip(folders, tss):  # the guard stopped one: the others keep this chunk
                if f.nonfinite is None and f.last_ckpt != done:
                    f.save(done, ts)
            break


def train_lockstep(
    configs: Sequence[Optional[TrainConfig]],
    outs: Sequence[str],
    resume: Sequence[bool],
    overwrite: bool = False,
    progress: bool = True,
    stop_after: Optional[int] = None,
    precompile: bool = False,
) -> list:
    """Train several runs with their agents in one program (one shared environment step), each into its
    own folder, as :func:`netm_jax.host_loop.train` would one by one. Returns the summaries, in order.

    ``resume[i]``: run i continues from its folder (``configs[i]`` is then ignored). The runs go on
    from the latest episode they all hold a checkpoint at (a kill between two runs' saves leaves one
    a checkpoint ahead: it steps back to the other's). They must share the env config, the
    number of episodes and (NETM's) GAIL schedule. NETM runs fill M_e first, each alone. A run the
    numerical guard stops raises :class:`NonFiniteError` after the others have been checkpointed.
    ``precompile=True``: the program compiles in a sibling process from the start, while this one
    builds the runs and fills M_e (:mod:`netm_jax.precompile`), and the first chunk loads it; so do each
    NETM run's init and GAIL round, each in a sibling of its own. Where a sibling fails, a line on stderr
    says so and its program compiles as usual."""
    if not (len(configs) == len(outs) == len(resume)) or not configs:
        raise ConfigError(
            f"train_lockstep: {len(configs)} configs, {len(outs)} folders, {len(resume)} resume flags: "
            "expected as many of each, >= 1"
        )
    for o, r in zip(outs, resume):  # every folder's refusal before any run's folder (or sibling) starts
        check_run_dir(o, overwrite, resume=r)
    check_stops(None, stop_after)
    at = _common_checkpoint(outs, resume)
    t_setup, log = time.perf_counter(), _stderr if progress else None
    siblings = _start_precompile(configs, outs, resume, at or 0) if precompile else {}
    folders = []
    try:
        setup_s = _open_folders(folders, configs, outs, resume, overwrite, stop_after, at, siblings, log)
        cfgs = [f.config for f in folders]
        lockstep.check_trainable_together(cfgs)
        learners = [make_learner(c, c.env.observation_size, f.pipeline) for c, f in zip(cfgs, folders)]
        every, refresh = lockstep_gail_schedule(cfgs, [f.pipeline for f in folders])
        rounds = {}
        for i, (lr, f) in enumerate(zip(learners, folders)):
            if f.pipeline is not None:
                wrap = wrapper(siblings.get(("round", i)), log)
                rounds[i] = on_state(gail_rounds_program(lr) if wrap is None else wrap(gail_rounds_program(lr)))
        episodes = lockstep.jit_run(lockstep.make_lockstep(cfgs, learners=learners)[1])
        first = block_length(next_chunk(cfgs[0], every, folders[0].done), every)  # the first call's episodes
        with stop_on_signals(folders):
            t_prefill = time.perf_counter()
            for i in rounds:
                if folders[i].done == 0:
                    folders[i].ts, _ = prefill_expert_pool(
                        cfgs[i],
                        learners[i],
                        folders[i].ts,
                        folders[i].run_dir,
                        progress,
                        rounds=rounds[i],
                        should_stop=lambda: folders[0].interrupted,
                    )
                    if folders[0].interrupted:
                        raise Interrupted(folders[0].interrupted, "stopped during a NETM run's GAIL pre-fill")
            if progress:
                _print_setup(outs, folders, setup_s, t_setup, t_prefill)
            if (
                "chunk" in siblings and folders[0].done < cfgs[0].episodes
            ):  # after the line above: a wait is its own figure
                episodes = _use_chunk_sibling(episodes, siblings["chunk"], first, log)

            def all_rounds(
                tss, k
            ):  # each refreshing NETM run's GAIL round after a block, as run_blocks calls one run's
                return tuple(rounds[i](ts, k)[0] if i in refresh else ts for i, ts in enumerate(tss)), None

            _step_grid(folders, cfgs, episodes, all_rounds, tuple(f.ts for f in folders), every, progress)
        bad = [f for f in folders if f.nonfinite is not None]
        if bad:
            raise NonFiniteError(bad[0].nonfinite)
        return [f.finish() for f in folders]  # before the folders close: their locks cover these writes
    finally:
        for f in folders:
            f.close()
        for s in siblings.values():
            s.close()
