"""The thin host loop: runs jitted chunks of episodes, prints progress, writes the run folder.

    summary = runner.train(config, "runs/sac-static")

Run folder: ``config.json`` (the resolved config), ``metrics.jsonl`` (per episode, every seed),
``tensorboard/``, ``agent.msgpack`` (final agent states of all seeds), ``summary.json``.
How the episodes between two chunk boundaries are stepped is :mod:`netm_jax.train_loops`'s: the
MJX backend runs each chunk as one ``jit(vmap(...))`` program over the seeds; the CPU backend
steps MuJoCo C from Python and calls the same learner functions, jitted and vmapped over the
seeds, around it, or with ``cpu_loop="jit"`` runs the MJX backend's chunks around its jittable
env (``envs/callback_env.py``). Here: the state's init, NETM's GAIL pre-fill, checkpoints and
resumption, the stops, and lockstep grids (:func:`train_lockstep`).
"""

from __future__ import annotations

import contextlib
import functools
import json
import pathlib
import shutil
import signal
import sys
import time
from typing import Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from netm_jax import checkpoint, config_io, sharding, validation
from netm_jax.compile_ahead import CompileAhead, calling_compiled
from netm_jax.envs.scene import load_scene
from netm_jax.logger import RunLogger, read_metrics
from netm_jax.run_dir import check_room_for_run, check_run_dir, prepare_run_dir
from netm_jax.sharding import vmap_seeds
from netm_jax.train import EPISODE_METRICS, NONFINITE, gail_every, gail_parts, gail_rounds, make_learner, make_pipeline, with_gail_parts
from netm_jax.train_config import TrainConfig
from netm_jax.train_loops import block_length, next_chunk, run_blocks, training_loop
from netm_jax.validation import ConfigError


class NonFiniteError(RuntimeError):
    """Training met a NaN/inf; ``diagnostic`` says which seed, episode and quantity."""

    def __init__(self, diagnostic: dict):
        self.diagnostic = diagnostic
        super().__init__(
            f"non-finite {diagnostic['quantity']} in seed {diagnostic['seed']} at episode {diagnostic['episode']}; "
            f"last good checkpoint: episode {diagnostic['last_checkpoint_episode']}"
        )


def _nbytes(tree) -> int:
    return int(sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(tree) if hasattr(x, "dtype")))


def final_100(metrics: dict, tail: slice) -> dict:
    """Mean over the seeds' last-100 episodes, and the spread of the seeds' own means."""
    return {k: {"mean": float(metrics[k][:, tail].mean()), "std_over_seeds": float(metrics[k][:, tail].mean(axis=1).std())}
            for k in ("reward", "accuracy", "safe_rate", "success")}  # fmt: skip


def seed_keys(config: TrainConfig):
    """Agent i's key: seed + i, or in a sweep of G groups seed + i % (seeds / G), so that each group
    meets the same seeds as a run of its own."""
    return jnp.stack([jax.random.PRNGKey(config.seed + i % config.per_group()) for i in range(config.seeds)])


class Progress:
    """One line per chunk. Steps/s is over the latest chunk, so the first line (which includes
    compilation) is the only slow one."""

    def __init__(self, total: int, stream=sys.stderr, enabled: bool = True):
        self.total, self.stream, self.enabled = total, stream, enabled
        self.last_t, self.last_steps = time.perf_counter(), 0

    def update(self, done: int, env_steps: int, metrics: dict):
        now = time.perf_counter()
        rate = (env_steps - self.last_steps) / max(now - self.last_t, 1e-9)
        self.last_t, self.last_steps = now, env_steps
        if not self.enabled:
            return
        last = {k: float(np.mean(np.asarray(v)[:, -1])) for k, v in metrics.items()}
        width = 24
        filled = int(width * done / self.total)
        self.stream.write(
            f"[{'#' * filled}{'.' * (width - filled)}] episode {done}/{self.total} | {rate:,.0f} steps/s | "
            f"acc {100 * last['accuracy']:.1f}% | safe {100 * last['safe_rate']:.1f}% | reward {last['reward']:.0f}\n"
        )
        self.stream.flush()


def initial_state(config: TrainConfig, pipeline="auto", mesh=None, ahead=None, log=None):
    """The seeds' fresh training state (also the template a checkpoint restores into), split
    over ``mesh``'s devices when one is given (:mod:`netm_jax.sharding`). ``ahead``: the init
    program compiled elsewhere (a ``netm_jax.precompile.Precompile``), called where it fits;
    ``log``: where :func:`netm_jax.compile_ahead.calling_compiled` says whether it was."""
    pipeline = make_pipeline(config) if pipeline == "auto" else pipeline
    jitted, args = jit_init(config, pipeline, mesh)
    if ahead is not None:
        jitted = calling_compiled(jitted, ahead, log=log, label=f"precompile ({ahead.program})")
    return jitted(args)


def jit_init(config: TrainConfig, pipeline, mesh=None):
    """(jitted init over the seeds, its one argument: a tuple of seed keys, seed indices and NETM's
    demonstrations). The demonstrations are an argument, not constants: the program (the
    generator's behaviour cloning) is the same whatever the expert's successes, so it can be
    compiled before they are known (``netm_jax.precompile``)."""
    init = make_learner(config, config.env.observation_size, pipeline).init
    args = (seed_keys(config), jnp.arange(config.seeds))
    if pipeline is None:
        return jax.jit(lambda a: vmap_seeds(init, mesh)(*a)), args
    return jax.jit(lambda a: vmap_seeds(init, mesh, in_axes=(0, 0, None))(*a)), args + (pipeline.demos,)


class PrefillError(RuntimeError):
    """GAIL's pre-fill of M_e fell short of its target within its round budget."""


def gail_rounds_program(learner, mesh=None):
    """:func:`train.gail_rounds` jitted over the seeds, ``n`` static, the parts donated: the program
    :func:`jit_gail_rounds` calls, and the one ``netm_jax.precompile`` compiles ahead."""
    return sharding.jit_chunk(gail_rounds(learner), mesh)


def jit_gail_rounds(learner, mesh=None, ahead=None, log=None):
    """``rounds(ts, n) -> (ts, generator success (seeds, n))``: :func:`train.gail_rounds` jitted
    over the seeds, the parts it changes donated. The program sees only the GAIL state (its
    demonstrations included, as data) and M_e, so a lockstep grid's NETM-DDPG and NETM-SAC lower
    to the same one: with JAX's persistent compilation cache on (``JAX_COMPILATION_CACHE_DIR``),
    the second is read from the cache instead of compiled again. ``ahead``, ``log``: the program
    compiled elsewhere, as for :func:`initial_state`."""
    jitted = gail_rounds_program(learner, mesh)
    if ahead is not None:
        jitted = calling_compiled(jitted, ahead, log=log, label=f"precompile ({ahead.program})")

    def rounds(ts, n: int):
        parts, success = jitted(gail_parts(ts), n)
        return with_gail_parts(ts, parts), success

    return rounds


def prefill_expert_pool(config: TrainConfig, learner, ts, run_dir: Optional[pathlib.Path] = None, progress: bool = True,
                        rounds_per_call: int = 5, mesh=None, rounds=None):  # fmt: skip
    """Run GAIL rounds (jitted, vmapped over seeds) until every seed's M_e holds ``gail.prefill``
    transitions, or ``gail.prefill_max_rounds`` rounds have run. Writes ``gail_prefill.json``.
    ``rounds``: the jitted ``gail_rounds`` call (one round a call) training goes on to use, so
    it compiles once; built from ``learner`` when not given. A progress line every
    ``rounds_per_call`` rounds.

    Short of the target: :class:`PrefillError`, or with ``gail.fallback == "ntm"`` a warning and
    training goes on with what M_e holds (an empty pool is masked out: NTM)."""
    g = config.gail
    target = min(g.prefill, config.replay.expert_capacity)
    sizes = np.asarray(ts.replay.pools[0].size)
    if target == 0 or sizes.min() >= target:
        return ts, None
    rounds = jit_gail_rounds(learner, mesh) if rounds is None else rounds
    t0, done, success = time.perf_counter(), 0, []
    while done < g.prefill_max_rounds and sizes.min() < target:
        ts, s = rounds(ts, 1)
        done += 1
        success.append(np.asarray(s))
        sizes = np.asarray(ts.replay.pools[0].size)
        if progress and (done % rounds_per_call == 0 or sizes.min() >= target):
            print(f"gail pre-fill: round {done} | M_e {int(sizes.min()):,}/{target:,} (least-filled seed) | "
                  f"generator success {100 * float(np.mean(success[-rounds_per_call:])):.0f}%", file=sys.stderr)  # fmt: skip
    success = np.concatenate(success, axis=1)  # (seeds, rounds)
    report = {
        "target": target,
        "reached": bool(sizes.min() >= target),
        "rounds": done,
        "wall_s_incl_compile": time.perf_counter() - t0,
        "expert_pool_size": sizes.tolist(),
        "generator_success_by_round": success.mean(axis=0).tolist(),
        "generator_success_mean": float(success.mean()),
        "generator_envs": g.num_envs,
        "generator_episodes_per_round": g.generator_episodes,
        "disc_acc_expert": np.asarray(ts.gail.stats["disc_acc_expert"]).tolist(),
        "disc_acc_generator": np.asarray(ts.gail.stats["disc_acc_generator"]).tolist(),
    }
    if run_dir is not None:
        (run_dir / "gail_prefill.json").write_text(json.dumps(report, indent=2))
    if not report["reached"]:
        msg = (f"GAIL pre-fill: after {done} rounds (gail.prefill_max_rounds) M_e holds {sizes.tolist()} of {target} "
               f"transitions; the generator succeeded in {100 * report['generator_success_mean']:.1f}% of its episodes")  # fmt: skip
        if g.fallback != "ntm":
            raise PrefillError(msg + " (raise gail.prefill_max_rounds, or set gail.fallback=ntm to train on what there is)")
        print(f"warning: {msg}; gail.fallback='ntm': training on with what M_e holds", file=sys.stderr)
    return ts, report


def _check_stops(stop_accuracy, stop_after) -> None:
    """The early stops, checked before anything is written. Accuracy is a fraction of episodes (the
    progress line prints it as a percentage), so 62.69 for the paper's 62.69 % would never be reached."""
    if stop_accuracy is not None:
        try:
            validation.number("stop_accuracy", stop_accuracy, 0.0, 1.0, lo_open=True)
        except ConfigError as e:
            raise ConfigError(f"{e} (a fraction of episodes: 0.6269 for 62.69 %)") from None
    if stop_after is not None:
        validation.number("stop_after", stop_after, 1, None, integer=True)


def _timed(parts: dict, name: str, fn, *args):
    """``fn(*args)``, its seconds stored as ``parts[name]``."""
    t0 = time.perf_counter()
    out = fn(*args)
    parts[name] = time.perf_counter() - t0
    return out


def folder_parts_line(name: str, parts: dict) -> str:
    """A NETM run folder's set-up by part, the line ``train_lockstep`` prints, in the precompile lines'
    ``key_s value`` form (benchmarks/grid_log.py reads both alike)."""
    return f"lockstep: run folder {name}: " + ", ".join(f"{part}_s {s:.1f}" for part, s in parts.items())


class RunFolder:
    """One run's folder through one training call: opened (fresh, or resumed from its latest
    checkpoint, or the one at ``resume_at``), fed each chunk's state and metrics (the metrics log,
    the numerical guard, progress, early stops, checkpoints), then finished (``agent.msgpack``,
    ``summary.json``). :func:`train` drives one; :func:`train_lockstep` several at once."""

    def __init__(self, config: Optional[TrainConfig], out: str, overwrite: bool = False, resume: bool = False,
                 devices: Optional[int] = None, episodes: Optional[int] = None, progress: bool = True,
                 stop_accuracy: Optional[float] = None, stop_after: Optional[int] = None, resume_at: Optional[int] = None,
                 init_ahead=None, init_log=None):  # fmt: skip
        """``init_ahead``, ``init_log``: the init program compiled elsewhere, and where to say whether
        it was used (:func:`initial_state`'s ``ahead`` and ``log``)."""
        self.t_call = time.perf_counter()
        self.mngr, started = None, None
        # Seconds of the set-up's two slow parts: NETM's pipeline (the expert's demonstrations, rolled and
        # compiled here) and the initial state (NETM's behaviour-cloned generator). train_lockstep prints them.
        self.setup_parts = {}
        timed = functools.partial(_timed, self.setup_parts)
        _check_stops(stop_accuracy, stop_after)  # before the run folder is touched
        try:
            if resume:
                run_dir = check_run_dir(out, overwrite, resume=True)
                config = config_io.read_run_config(run_dir)
                mesh = sharding.seed_mesh(config.seeds, devices)
                load_scene(config.env.scene_path, config.env.contacts)  # a scene moved since: refused before the folder changes
                pipeline = timed("demonstrations", make_pipeline, config)
                self.mngr = checkpoint.manager(run_dir, config.keep_checkpoints)
                fresh = timed("initial_state", initial_state, config, pipeline, mesh, init_ahead, init_log)
                done, ts = checkpoint.restore_latest(self.mngr, fresh, resume_at)
                ts = sharding.place(ts, mesh)  # None (no checkpoint yet) stays None
                if ts is None:  # stopped before its first checkpoint: the same config and seed start again
                    ts = fresh
                    print(f"{out} has no complete checkpoint yet: starting it again from episode 0 (same config and seeds)", file=sys.stderr)
                else:
                    print(f"resuming {out} from episode {done}", file=sys.stderr)
                checkpoint.check_free_space(run_dir, _nbytes(ts), config.keep_checkpoints)  # before the folder changes
                if episodes is not None and episodes != config.episodes:
                    if episodes < done:
                        raise ConfigError(f"episodes={episodes} is below the {done} episodes {out!r} has done: allowed >= {done}")
                    config = config.replace(episodes=episodes)
                    checkpoint.write_atomic(run_dir / "config.json", json.dumps(config_io.to_dict(config), indent=2))
                    print(f"{out}: run length now {episodes} episodes", file=sys.stderr)
                checkpoint.truncate_metrics(run_dir, done)
                earlier = checkpoint.wall_at(run_dir, done)
            else:
                # Everything that can refuse comes before the run folder is touched (with --overwrite,
                # before the old run is deleted): the device count, the folder, the scene file (the
                # env itself is built later, by the run), the demonstrations, the initial state and
                # the disk's room for its checkpoints.
                mesh = sharding.seed_mesh(config.seeds, devices)
                check_run_dir(out, overwrite)
                load_scene(config.env.scene_path, config.env.contacts)  # MuJoCo's compile of the MJCF: milliseconds
                pipeline = timed("demonstrations", make_pipeline, config)
                done, ts = 0, timed("initial_state", initial_state, config, pipeline, mesh, init_ahead, init_log)
                check_room_for_run(out, overwrite, _nbytes(ts), config.keep_checkpoints)
                run_dir = prepare_run_dir(out, overwrite)
                started = run_dir
                checkpoint.write_atomic(run_dir / "config.json", json.dumps(config_io.to_dict(config), indent=2))
                self.mngr = checkpoint.manager(run_dir, config.keep_checkpoints)
                earlier = 0.0
        except BaseException:  # a refused resume or a full disk: the manager opened so far is closed, nothing else changes
            if self.mngr is not None:
                self.mngr.close()
            if started is not None:  # a new run that never began: no config.json left to make --out "hold a run"
                (started / "config.json").unlink(missing_ok=True)
                shutil.rmtree(started / "checkpoints", ignore_errors=True)
            raise
        self.config, self.run_dir, self.mesh, self.pipeline = config, run_dir, mesh, pipeline
        self.done, self.ts, self.earlier = done, ts, earlier
        self.stop_accuracy, self.stop_after = stop_accuracy, stop_after
        self.log = RunLogger(run_dir, config.seeds)
        self.bar = Progress(config.episodes, enabled=progress)
        self.bar.last_steps = done * config.env.episode_length * config.num_envs * config.seeds
        self.last_ckpt, self.interrupted, self.nonfinite = done, False, None
        self.t0 = time.perf_counter()

    def save(self, done: int, ts) -> None:
        checkpoint.save(self.mngr, done, ts)
        self.last_ckpt = done
        if self.earlier is not None:  # the run's wall-clock to this checkpoint, for the call that resumes it
            checkpoint.record_wall(self.run_dir, done, self.earlier + time.perf_counter() - self.t_call)

    def on_chunk(self, done: int, n: int, ts, metrics) -> bool:
        """Record the chunk that ended at episode ``done`` (``n`` episodes). True: stop here."""
        config, run_dir = self.config, self.run_dir
        metrics = {k: np.asarray(v) for k, v in metrics.items()}
        self.log.write(done - n, metrics)
        bad = np.stack([metrics[k] for k in NONFINITE]) > 0  # (quantity, seed, episode)
        if bad.any():
            # Keep the last good checkpoint and the state before this chunk; say where it broke.
            first = min(zip(*np.nonzero(bad)), key=lambda t: (t[2], t[1], t[0]))  # earliest episode first
            q, seed, ep = int(first[0]), int(first[1]), int(first[2])
            diag = {"seed": seed, "episode": done - n + ep + 1, "quantity": NONFINITE[q].removeprefix("nonfinite_"),
                    "all": {k: [[int(si), done - n + int(e) + 1] for si, e in np.argwhere(metrics[k] > 0)]
                            for k in NONFINITE if (metrics[k] > 0).any()},
                    "last_checkpoint_episode": self.last_ckpt}  # fmt: skip
            (run_dir / "diagnostic.json").write_text(json.dumps(diag, indent=2))
            self.nonfinite = diag
            print(f"non-finite {diag['quantity']} in seed {seed} at episode {diag['episode']}; stopped, "
                  f"last good checkpoint: episode {self.last_ckpt} (see diagnostic.json)", file=sys.stderr)  # fmt: skip
            return True
        self.ts, self.done = ts, done
        self.bar.update(done, done * config.env.episode_length * config.num_envs * config.seeds, metrics)
        stop = self.interrupted or (self.stop_after is not None and done >= self.stop_after)
        if self.stop_accuracy is not None:
            recent = read_metrics(run_dir)["accuracy"][:, :done][:, -100:]
            if recent.mean() >= self.stop_accuracy:
                print(f"stopping early: mean accuracy over the last {recent.shape[1]} episodes reached {recent.mean():.3f}", file=sys.stderr)
                stop = True
        if stop or done - self.last_ckpt >= config.checkpoint_every or done == config.episodes:
            self.save(done, ts)
        return stop

    def close(self) -> None:
        self.log.close()
        self.mngr.close()

    def finish(self) -> dict:
        """After the last chunk: the final agents and ``summary.json`` (raises the numerical guard's
        :class:`NonFiniteError` instead when it stopped the run). Returns the summary."""
        config, run_dir, mesh = self.config, self.run_dir, self.mesh
        wall = time.perf_counter() - self.t0
        if self.nonfinite is not None:
            raise NonFiniteError(self.nonfinite)
        (run_dir / "agent.msgpack").write_bytes(serialization.to_bytes(jax.device_get(self.ts.agent)))
        all_m = read_metrics(run_dir)
        tail = slice(-min(100, all_m["accuracy"].shape[1]), None)
        summary = {
            "episodes": int(all_m["accuracy"].shape[1]),
            "seeds": config.seeds,
            "wall_s": wall,
            # Earlier calls' wall-clock up to the checkpoint this call resumed from (0 for a fresh run;
            # None when that checkpoint predates the record), so that a run cut across sessions reports its whole time.
            "wall_s_earlier": self.earlier,
            "device": getattr(jax.devices()[0], "device_kind", jax.devices()[0].platform),
            "devices": 1 if mesh is None else mesh.size,
            "interrupted": self.interrupted,
            "final_100": final_100(all_m, tail),
        }
        if config.groups() > 1:  # the sweeps: each group's own figures
            n = config.per_group()
            summary["groups"] = [{**label, "seeds": [g * n, (g + 1) * n],
                                  "final_100": final_100({k: v[g * n:(g + 1) * n] for k, v in all_m.items()}, tail)}
                                 for g, label in enumerate(config.group_labels())]  # fmt: skip
        (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        return summary


@contextlib.contextmanager
def _ctrl_c_stops(folders):
    """Ctrl-C once: every run finishes its chunk and writes a checkpoint; twice: abort."""

    def interrupt(signum, frame):
        if folders[0].interrupted:
            raise KeyboardInterrupt
        for f in folders:
            f.interrupted = True
        print("interrupted: finishing this chunk, then writing a checkpoint (Ctrl-C again to abort)", file=sys.stderr)

    previous = signal.signal(signal.SIGINT, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _stderr(line: str) -> None:
    print(line, file=sys.stderr)


def train(
    config: TrainConfig,
    out: str,
    overwrite: bool = False,
    progress: bool = True,
    stop_accuracy: Optional[float] = None,
    resume: bool = False,
    stop_after: Optional[int] = None,
    devices: Optional[int] = None,
    episodes: Optional[int] = None,
) -> dict:
    """Train ``config.seeds`` agents side by side and write the run folder. Returns the summary.

    With ``resume`` the run in ``out`` continues from its latest complete checkpoint, under the
    config saved there (``config`` is then ignored). Ctrl-C, or reaching ``stop_after``
    episodes (for runs split across sessions), stops at the next chunk boundary with a
    checkpoint; ``--resume`` then continues it. ``devices``: how many local devices the seeds
    are split over (None or 0: all that divide the seeds evenly; results do not depend on it).
    ``episodes`` (with ``resume``): a new length for the run, at least the episodes it has done; a
    finished run continues to it as if it had been started with that length (PER's beta anneal,
    the one schedule that depends on the length, then follows the new length from there).
    """
    folder = RunFolder(config, out, overwrite, resume, devices, episodes, progress, stop_accuracy, stop_after)
    config, mesh, pipeline = folder.config, folder.mesh, folder.pipeline
    with _ctrl_c_stops([folder]):
        run = training_loop(config)
        # One learner for the pre-fill and the loop, and one jitted GAIL round for both: it compiles once.
        learner = make_learner(config, config.env.observation_size, pipeline)
        rounds = jit_gail_rounds(learner, mesh) if pipeline is not None else None
        try:
            if pipeline is not None and folder.done == 0:
                folder.ts, _ = prefill_expert_pool(config, learner, folder.ts, folder.run_dir, progress, mesh=mesh, rounds=rounds)
            if folder.done < config.episodes:
                run(config, folder.on_chunk, folder.ts, folder.done, pipeline, mesh, learner, rounds)
        finally:
            folder.close()
    return folder.finish()


def lockstep_gail_schedule(configs, pipelines):
    """(every, refreshing runs) of runs in one program: the learner episodes between GAIL rounds
    (0: none) and the indices of the runs that get a round after each block. NETM runs with
    ``gail.every > 0`` must share it; one with ``every = 0`` has its pre-fill and no more rounds,
    as in a program of its own; the other runs have none."""
    everys = [gail_every(c, p) for c, p in zip(configs, pipelines)]
    if len(set(everys) - {0}) > 1:
        raise ConfigError(f"train_lockstep: the NETM runs' gail.every differ ({sorted(set(everys) - {0})}); their GAIL rounds share one schedule")
    return max(everys, default=0), {i for i, e in enumerate(everys) if e > 0}


def _start_precompile(configs, outs, resume, done: int) -> dict:
    """``netm_jax.precompile.Precompile`` siblings, each started now: "chunk", the runs' program for
    their first call's episodes, and for each NETM run i ("init", i), its init (the generator's
    behaviour cloning) and ("round", i), its GAIL round. Empty where a run's config cannot be read
    yet (its folder's own error comes next, from RunFolder)."""
    from netm_jax.precompile import Precompile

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


def train_lockstep(configs: Sequence[Optional[TrainConfig]], outs: Sequence[str], resume: Sequence[bool], overwrite: bool = False,
                   progress: bool = True, stop_after: Optional[int] = None, compile_ahead: bool = False, precompile: bool = False) -> list:  # fmt: skip
    """Train several runs with their agents in one program (:mod:`netm_jax.lockstep`: one shared
    environment step), each into its own folder, as :func:`train` would one by one. Returns the
    summaries, in order.

    ``resume[i]``: run i continues from its folder (``configs[i]`` is then ignored). The runs go on
    from the latest episode they all hold a checkpoint at (a kill between two runs' saves leaves one
    a checkpoint ahead: it steps back to the other's). They must share the env config, the
    number of episodes and (NETM's) GAIL schedule. NETM runs fill M_e first, each alone. A run the
    numerical guard stops raises :class:`NonFiniteError` after the others have been checkpointed.
    ``compile_ahead=True``: the program compiles in a thread during the pre-fill
    (:mod:`netm_jax.compile_ahead`) instead of at its first call. Off by default: on an H200 it
    made two runs' first chunk later, 243.7 s against 197.2 s, for the thread's Python lowering
    slows the pre-fill (benchmarks/compile_ahead_ab.py, benchmarks/NOTES.md).
    ``precompile=True``: the program compiles in a sibling process from the start, while this one
    builds the runs and fills M_e (:mod:`netm_jax.precompile`: its own GIL), and the first chunk
    loads it; so do each NETM run's init (its generator's behaviour cloning) and GAIL round, each
    in a sibling of its own, loaded by its run folder and its pre-fill. Where a sibling fails, a
    line on stderr says so and its program compiles as usual.
    """
    from netm_jax import lockstep

    if compile_ahead and precompile:
        raise ConfigError("train_lockstep: compile_ahead and precompile both compile the program ahead; choose one")
    if not (len(configs) == len(outs) == len(resume)) or not configs:
        raise ConfigError(f"train_lockstep: {len(configs)} configs, {len(outs)} folders, {len(resume)} resume flags: expected as many of each, >= 1")
    for o, r in zip(outs, resume):  # every folder's refusal before any run's folder (or sibling) starts
        check_run_dir(o, overwrite, resume=r)
    _check_stops(None, stop_after)
    at = None
    if any(resume):
        held = [set(checkpoint.steps(pathlib.Path(o))) if r else {0} for o, r in zip(outs, resume)]
        at = max(set.intersection(*[h | {0} for h in held]))  # 0: from the start (a fresh run, or none in common)
    folders, setup_s = [], []  # setup_s: each folder's seconds (states; NETM's demonstrations and BC-warmed generator)
    t_setup = time.perf_counter()
    log = _stderr if progress else None
    siblings = _start_precompile(configs, outs, resume, at or 0) if precompile else {}
    sibling = siblings.get("chunk")
    try:
        for i, (c, o, r) in enumerate(zip(configs, outs, resume)):
            t0 = time.perf_counter()
            folders.append(RunFolder(c, o, overwrite, r, devices=1, progress=False, stop_after=stop_after, resume_at=at if r else None,
                                     init_ahead=siblings.get(("init", i)), init_log=log))  # fmt: skip
            setup_s.append(time.perf_counter() - t0)
        cfgs = [f.config for f in folders]
        lockstep.check_trainable_together(cfgs)
        learners = [make_learner(c, c.env.observation_size, f.pipeline) for c, f in zip(cfgs, folders)]
        every, refresh = lockstep_gail_schedule(cfgs, [f.pipeline for f in folders])
        rounds = {i: jit_gail_rounds(lr, ahead=siblings.get(("round", i)), log=log) for i, (lr, f) in enumerate(zip(learners, folders))
                  if f.pipeline is not None}  # fmt: skip
        _, run = lockstep.make_lockstep(cfgs, learners=learners)
        episodes = lockstep.jit_run(run)
        done, total = folders[0].done, cfgs[0].episodes
        start, first = done, block_length(next_chunk(cfgs[0], every, done), every)  # first: the first call's episodes
        if done < total and compile_ahead:
            # The program's compile (a minute or more for a grid on a GPU) runs while the NETM runs fill M_e.
            episodes = calling_compiled(episodes, CompileAhead(episodes, tuple(f.ts for f in folders), first), log=log)
        with _ctrl_c_stops(folders):
            t_prefill = time.perf_counter()
            for i in rounds:
                if folders[i].done == 0:
                    folders[i].ts, _ = prefill_expert_pool(cfgs[i], learners[i], folders[i].ts, folders[i].run_dir, progress, rounds=rounds[i])
            tss = tuple(f.ts for f in folders)
            if progress:  # where the time before the first chunk goes (issue 7, target 4: a grid's setup is a third of it)
                runs = ", ".join(f"{pathlib.Path(o).name} {t:.1f}" for o, t in zip(outs, setup_s))
                print(f"lockstep: setup {t_prefill - t_setup:.1f} s (run folders: {runs}; learners and program {t_prefill - t_setup - sum(setup_s):.1f}), "
                      f"GAIL pre-fill {time.perf_counter() - t_prefill:.1f} s", file=sys.stderr)  # fmt: skip
                for o, f in zip(outs, folders):  # a NETM folder's set-up is most of the line's (72 s of 90 on an H200)
                    if f.pipeline is not None:
                        print(folder_parts_line(pathlib.Path(o).name, f.setup_parts), file=sys.stderr)
            if sibling is not None and done < total:  # after the line above: a wait for the sibling is its own figure (waited_s)
                if sibling.static != (first,):
                    sibling.close()  # it would only take cores from the training
                    _stderr(f"precompile: its program is for {sibling.static[0]} episodes a call, this run's first is another: not used")
                else:
                    try:
                        sibling.get()
                        episodes = calling_compiled(episodes, sibling, log=log, label="precompile")
                    except RuntimeError as e:  # the sibling failed: compile here, as without it
                        _stderr(f"{e}; the program compiles here instead")

            def all_rounds(tss, k):  # each refreshing NETM run's GAIL round after a block, as run_blocks calls one run's
                return tuple(rounds[i](ts, k)[0] if i in refresh else ts for i, ts in enumerate(tss)), None

            agents = sum(c.seeds * c.num_envs for c in cfgs)
            t_last = time.perf_counter()
            while done < total:
                n = next_chunk(cfgs[0], every, done)
                tss, per_run = run_blocks(episodes, all_rounds, tss, n, every)
                done += n
                stops = [f.on_chunk(done, n, ts, m) for f, ts, m in zip(folders, tss, per_run)]
                if progress:
                    now = time.perf_counter()
                    accs = " ".join(f"{100 * float(np.mean(m['accuracy'])):.0f}" for m in per_run)
                    first_chunk = f" | first chunk {now - t_last:.1f} s, compile included" if done - n == start else ""
                    print(f"lockstep: episode {done}/{total} | {n * cfgs[0].env.episode_length * agents / (now - t_last):,.0f} steps/s "
                          f"| {len(cfgs)} runs, {agents} agents | acc % by run: {accs}{first_chunk}", file=sys.stderr)  # fmt: skip
                    t_last = now
                if any(stops):
                    for f, ts in zip(folders, tss):  # the guard stopped one: the others keep this chunk
                        if f.nonfinite is None and f.last_ckpt != done:
                            f.save(done, ts)
                    break
    finally:
        for f in folders:
            f.close()
        for s in siblings.values():
            s.close()
    bad = [f for f in folders if f.nonfinite is not None]
    if bad:
        raise NonFiniteError(bad[0].nonfinite)
    return [f.finish() for f in folders]


__all__ = ["train", "train_lockstep", "prepare_run_dir", "EPISODE_METRICS"]
