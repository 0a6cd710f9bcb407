"""A run folder through one training call: its refusals, its preparation, and what is written into it.

    folder = RunFolder(config, "runs/sac-static")          # or resume=True: the saved config and checkpoint
    stop = folder.on_chunk(done, n, ts, metrics)           # after each chunk: metrics, guard, progress, checkpoint
    summary = folder.finish()                              # agent.msgpack, summary.json

Contents: ``config.json`` (the resolved config), ``metrics.jsonl`` (per episode, every seed),
``tensorboard/``, ``checkpoints/``, ``wall.json`` (the wall-clock at each checkpoint), and at the end
``agent.msgpack`` (the final agent states of all seeds) and ``summary.json``; NETM's
``gail_prefill.json``; ``diagnostic.json`` where the numerical guard stopped the run.

Every refusal comes before the folder changes: ``--out`` is a file, it holds a run and ``--overwrite``
is off, ``--resume`` names a folder with no run, the scene or the demonstrations fail, or the disk has
no room for the run's checkpoints (where ``--overwrite`` would delete an old run, that run's bytes count
as free, so that a refusal for room never loses it).
"""

from __future__ import annotations

import functools
import json
import pathlib
import shutil
import sys
import time
from typing import Optional

import jax
import numpy as np
from flax import serialization

from netm_jax import checkpoint, config_io, sharding, validation
from netm_jax.envs.scene import load_scene
from netm_jax.gail import pipeline as gail_pipeline
from netm_jax.progress import Progress
from netm_jax.learner import NONFINITE
from netm_jax.logger import RunLogger, read_metrics
from netm_jax.train import initial_state
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError

RUN_MARKERS = ("config.json", "metrics.jsonl", "metrics.jsonl.gz", "checkpoints")


class NonFiniteError(RuntimeError):
    """Training met a NaN/inf; ``diagnostic`` says which seed, episode and quantity."""

    def __init__(self, diagnostic: dict):
        self.diagnostic = diagnostic
        super().__init__(
            f"non-finite {diagnostic['quantity']} in seed {diagnostic['seed']} at episode {diagnostic['episode']}; "
            f"last good checkpoint: episode {diagnostic['last_checkpoint_episode']}"
        )


def holds_run(run_dir: pathlib.Path) -> bool:
    return run_dir.is_dir() and any((run_dir / m).exists() for m in RUN_MARKERS)


def check_run_dir(out: str, overwrite: bool, resume: bool = False) -> pathlib.Path:
    """The refusals that change nothing: ``out`` is a file, or holds a run and ``overwrite`` is off;
    with ``resume``, ``out`` holds no run to continue."""
    run_dir = pathlib.Path(out)
    if resume:
        if not (run_dir / "config.json").is_file():
            raise ConfigError(f"--resume: {out!r} holds no run (config.json is missing)")
        return run_dir
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError(f"--out {out!r} exists and is not a folder")
    if holds_run(run_dir) and not overwrite:
        raise ConfigError(f"--out {out!r} already holds a run; pass --overwrite to replace it (nothing was changed)")
    return run_dir


def check_room_for_run(out: str, overwrite: bool, state_bytes: int, keep: int) -> None:
    """Whether ``out``'s disk holds a new run's checkpoints, before anything there is replaced: the
    space of the run that ``overwrite`` would delete counts as free."""
    run_dir = pathlib.Path(out).absolute()
    existing = run_dir
    while not existing.exists():
        existing = existing.parent
    freed = 0
    if overwrite and holds_run(run_dir):
        freed = sum(f.stat().st_size for f in run_dir.rglob("*") if f.is_file() and not f.is_symlink())
    checkpoint.check_free_space(existing, state_bytes, keep, freed=freed, out=out)


def prepare_run_dir(out: str, overwrite: bool) -> pathlib.Path:
    """The folder made (or an old run in it deleted, with ``overwrite``) and checked writable."""
    run_dir = check_run_dir(out, overwrite)
    if holds_run(run_dir):
        for m in (
            "config.json",
            "metrics.jsonl",
            "metrics.jsonl.gz",
            "agent.msgpack",
            "summary.json",
            checkpoint.WALL_FILE,
        ):
            (run_dir / m).unlink(missing_ok=True)
        for d in ("tensorboard", "checkpoints"):
            shutil.rmtree(run_dir / d, ignore_errors=True)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".write-test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as err:
        raise ConfigError(f"--out {out!r} is not writable: {err.strerror}") from None
    return run_dir


def check_stops(stop_accuracy, stop_after) -> None:
    """The early stops, checked before anything is written. Accuracy is a fraction of episodes (the
    progress line prints it as a percentage), so 62.69 for the paper's 62.69 % would never be reached."""
    if stop_accuracy is not None:
        try:
            validation.number("stop_accuracy", stop_accuracy, 0.0, 1.0, lo_open=True)
        except ConfigError as e:
            raise ConfigError(f"{e} (a fraction of episodes: 0.6269 for 62.69 %)") from None
    if stop_after is not None:
        validation.number("stop_after", stop_after, 1, None, integer=True)


def final_100(metrics: dict, tail: slice) -> dict:
    """Mean over the seeds' last-100 episodes, and the spread of the seeds' own means."""
    return {
        k: {"mean": float(metrics[k][:, tail].mean()), "std_over_seeds": float(metrics[k][:, tail].mean(axis=1).std())}
        for k in ("reward", "accuracy", "safe_rate", "success")
    }


def state_bytes(tree) -> int:
    return int(sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(tree) if hasattr(x, "dtype")))


def _timed(parts: dict, name: str, fn, *args):
    """``fn(*args)``, its seconds stored as ``parts[name]``."""
    t0 = time.perf_counter()
    out = fn(*args)
    parts[name] = time.perf_counter() - t0
    return out


def folder_parts_line(name: str, parts: dict) -> str:
    """A NETM run folder's set-up by part, the line the lockstep grid prints (benchmarks/table2_grid.py reads it)."""
    return f"lockstep: run folder {name}: " + ", ".join(f"{part}_s {s:.1f}" for part, s in parts.items())


class RunFolder:
    """One run's folder through one training call: opened (fresh, or resumed from its latest
    checkpoint, or the one at ``resume_at``), fed each chunk's state and metrics (the metrics log,
    the numerical guard, progress, early stops, checkpoints), then finished (``agent.msgpack``,
    ``summary.json``). :func:`netm_jax.host_loop.train` drives one; the lockstep grid several at once.
    ``wrap_init``: given the jitted init, what to call instead (``train.initial_state``'s ``wrap``)."""

    def __init__(
        self,
        config: Optional[TrainConfig],
        out: str,
        overwrite: bool = False,
        resume: bool = False,
        devices: Optional[int] = None,
        episodes: Optional[int] = None,
        progress: bool = True,
        stop_accuracy: Optional[float] = None,
        stop_after: Optional[int] = None,
        resume_at: Optional[int] = None,
        wrap_init=None,
    ):
        self.t_call = time.perf_counter()
        self.mngr, self._started = None, None
        # Seconds of the set-up's two slow parts: NETM's pipeline (the expert's demonstrations, rolled and
        # compiled here) and the initial state (NETM's behaviour-cloned generator). The lockstep grid prints them.
        self.setup_parts = {}
        check_stops(stop_accuracy, stop_after)  # before the run folder is touched
        try:
            if resume:
                opened = self._open_resumed(out, devices, episodes, resume_at, wrap_init)
            else:
                opened = self._open_fresh(config, out, overwrite, devices, wrap_init)
        except (
            BaseException
        ):  # a refused resume or a full disk: the manager opened so far is closed, nothing else changes
            if self.mngr is not None:
                self.mngr.close()
            if self._started is not None:  # a new run that never began: no config.json left to make --out "hold a run"
                (self._started / "config.json").unlink(missing_ok=True)
                shutil.rmtree(self._started / "checkpoints", ignore_errors=True)
            raise
        self.config, self.run_dir, self.mesh, self.pipeline, self.done, self.ts, self.earlier = opened
        self.stop_accuracy, self.stop_after = stop_accuracy, stop_after
        self.log = RunLogger(self.run_dir, self.config.seeds)
        self.bar = Progress(self.config.episodes, enabled=progress)
        self.bar.last_steps = self.done * self._steps_per_episode()
        self.last_ckpt, self.interrupted, self.nonfinite = self.done, False, None
        self.t0 = time.perf_counter()

    def _steps_per_episode(self) -> int:
        c = self.config
        return c.env.episode_length * c.num_envs * c.seeds

    def _open_fresh(self, config, out, overwrite, devices, wrap_init):
        """Everything that can refuse comes before the run folder is touched (with ``overwrite``, before the
        old run is deleted): the device count, the folder, the scene file (the env itself is built later,
        by the run), the demonstrations, the initial state and the disk's room for its checkpoints."""
        timed = functools.partial(_timed, self.setup_parts)
        mesh = sharding.seed_mesh(config.seeds, devices)
        check_run_dir(out, overwrite)
        load_scene(config.env.scene_path, config.env.contacts)  # MuJoCo's compile of the MJCF: milliseconds
        pipeline = timed("demonstrations", gail_pipeline.for_run, config)
        ts = timed("initial_state", initial_state, config, pipeline, mesh, wrap_init)
        check_room_for_run(out, overwrite, state_bytes(ts), config.keep_checkpoints)
        run_dir = self._started = prepare_run_dir(out, overwrite)
        checkpoint.write_atomic(run_dir / "config.json", json.dumps(config_io.to_dict(config), indent=2))
        self.mngr = checkpoint.manager(run_dir, config.keep_checkpoints)
        return config, run_dir, mesh, pipeline, 0, ts, 0.0

    def _open_resumed(self, out, devices, episodes, resume_at, wrap_init):
        """The saved config and the latest (or ``resume_at``'s) complete checkpoint; a run stopped before its
        first checkpoint starts again from episode 0 with the same config and seeds."""
        timed = functools.partial(_timed, self.setup_parts)
        run_dir = check_run_dir(out, False, resume=True)
        config = config_io.read_run_config(run_dir)
        mesh = sharding.seed_mesh(config.seeds, devices)
        load_scene(config.env.scene_path, config.env.contacts)  # a scene moved since: refused before the folder changes
        pipeline = timed("demonstrations", gail_pipeline.for_run, config)
        self.mngr = checkpoint.manager(run_dir, config.keep_checkpoints)
        fresh = timed("initial_state", initial_state, config, pipeline, mesh, wrap_init)
        done, ts = checkpoint.restore_latest(self.mngr, fresh, resume_at)
        ts = sharding.place(ts, mesh)  # None (no checkpoint yet) stays None
        if ts is None:
            ts = fresh
            print(
                f"{out} has no complete checkpoint yet: starting it again from episode 0 (same config and seeds)",
                file=sys.stderr,
            )
        else:
            print(f"resuming {out} from episode {done}", file=sys.stderr)
        checkpoint.check_free_space(run_dir, state_bytes(ts), config.keep_checkpoints)  # before the folder changes
        if episodes is not None and episodes != config.episodes:
            if episodes < done:
                raise ConfigError(
                    f"episodes={episodes} is below the {done} episodes {out!r} has done: allowed >= {done}"
                )
            config = config.replace(episodes=episodes)
            checkpoint.write_atomic(run_dir / "config.json", json.dumps(config_io.to_dict(config), indent=2))
            print(f"{out}: run length now {episodes} episodes", file=sys.stderr)
        checkpoint.truncate_metrics(run_dir, done)
        return config, run_dir, mesh, pipeline, done, ts, checkpoint.wall_at(run_dir, done)

    def save(self, done: int, ts) -> None:
        checkpoint.save(self.mngr, done, ts)
        self.last_ckpt = done
        if self.earlier is not None:  # the run's wall-clock to this checkpoint, for the call that resumes it
            checkpoint.record_wall(self.run_dir, done, self.earlier + time.perf_counter() - self.t_call)

    def _guard(self, done: int, n: int, metrics: dict) -> bool:
        """The numerical guard: True (and ``diagnostic.json`` written) where the chunk saw a non-finite value.
        The last good checkpoint and the state before this chunk are kept."""
        bad = np.stack([metrics[k] for k in NONFINITE]) > 0  # (quantity, seed, episode)
        if not bad.any():
            return False
        first = min(zip(*np.nonzero(bad)), key=lambda t: (t[2], t[1], t[0]))  # earliest episode first
        q, seed, ep = int(first[0]), int(first[1]), int(first[2])
        diag = {
            "seed": seed,
            "episode": done - n + ep + 1,
            "quantity": NONFINITE[q].removeprefix("nonfinite_"),
            "all": {
                k: [[int(si), done - n + int(e) + 1] for si, e in np.argwhere(metrics[k] > 0)]
                for k in NONFINITE
                if (metrics[k] > 0).any()
            },
            "last_checkpoint_episode": self.last_ckpt,
        }
        (self.run_dir / "diagnostic.json").write_text(json.dumps(diag, indent=2))
        self.nonfinite = diag
        print(
            f"non-finite {diag['quantity']} in seed {seed} at episode {diag['episode']}; stopped, "
            f"last good checkpoint: episode {self.last_ckpt} (see diagnostic.json)",
            file=sys.stderr,
        )
        return True

    def on_chunk(self, done: int, n: int, ts, metrics) -> bool:
        """Record the chunk that ended at episode ``done`` (``n`` episodes). True: stop here."""
        metrics = {k: np.asarray(v) for k, v in metrics.items()}
        self.log.write(done - n, metrics)
        if self._guard(done, n, metrics):
            return True
        self.ts, self.done = ts, done
        self.bar.update(done, done * self._steps_per_episode(), metrics)
        stop = self.interrupted or (self.stop_after is not None and done >= self.stop_after)
        if self.stop_accuracy is not None:
            recent = read_metrics(self.run_dir)["accuracy"][:, :done][:, -100:]
            if recent.mean() >= self.stop_accuracy:
                print(
                    f"stopping early: mean accuracy over the last {recent.shape[1]} episodes reached "
                    f"{recent.mean():.3f}",
                    file=sys.stderr,
                )
                stop = True
        if stop or done - self.last_ckpt >= self.config.checkpoint_every or done == self.config.episodes:
            self.save(done, ts)
        return stop

    def close(self) -> None:
        self.log.close()
        self.mngr.close()

    def _summary(self, wall: float) -> dict:
        config, mesh = self.config, self.mesh
        all_m = read_metrics(self.run_dir)
        tail = slice(-min(100, all_m["accuracy"].shape[1]), None)
        summary = {
            "episodes": int(all_m["accuracy"].shape[1]),
            "seeds": config.seeds,
            "wall_s": wall,
            # Earlier calls' wall-clock up to the checkpoint this call resumed from (0 for a fresh run;
            # None when that checkpoint has no record), so that a run cut across calls reports its whole time.
            "wall_s_earlier": self.earlier,
            "device": getattr(jax.devices()[0], "device_kind", jax.devices()[0].platform),
            "devices": 1 if mesh is None else mesh.size,
            "interrupted": self.interrupted,
            "final_100": final_100(all_m, tail),
        }
        if config.groups() > 1:  # the sweeps: each group's own figures
            n = config.per_group()
            summary["groups"] = [
                {
                    **label,
                    "seeds": [g * n, (g + 1) * n],
                    "final_100": final_100({k: v[g * n : (g + 1) * n] for k, v in all_m.items()}, tail),
                }
                for g, label in enumerate(config.group_labels())
            ]
        return summary

    def finish(self) -> dict:
        """After the last chunk: the final agents and ``summary.json`` (raises the numerical guard's
        :class:`NonFiniteError` instead when it stopped the run). Returns the summary."""
        wall = time.perf_counter() - self.t0
        if self.nonfinite is not None:
            raise NonFiniteError(self.nonfinite)
        (self.run_dir / "agent.msgpack").write_bytes(serialization.to_bytes(jax.device_get(self.ts.agent)))
        summary = self._summary(wall)
        (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        return summary
