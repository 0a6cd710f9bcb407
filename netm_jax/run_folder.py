"""A run folder through one training call: what is written into it, and how it is resumed.

    folder = RunFolder(config, "runs/sac-static")          # or resume=True: the saved config and checkpoint
    stop = folder.on_chunk(done, n, ts, metrics)           # after each chunk: metrics, guard, progress, checkpoint
    summary = folder.finish()                              # agent.msgpack, summary.json
    folder.close()                                         # the lock released last

Contents: ``config.json`` (the resolved config), ``metrics.jsonl`` (per episode, every seed),
``tensorboard/``, ``checkpoints/``, ``wall.json`` (the wall-clock at each checkpoint), and at the end
``agent.msgpack`` (the final agent states of all seeds) and ``summary.json``; NETM's
``gail_prefill.json``; ``diagnostic.json`` where the numerical guard stopped the run;
``corrupt_checkpoints/`` where a resume found damaged ones; ``.lock`` while a process has it open
(:mod:`netm_jax.run_lock`). Every file but the append-only metrics is written atomically
(:mod:`netm_jax.files`). The refusals before a run opens the folder are in
:mod:`netm_jax.run_folder_checks`; a resume never deletes what it cannot train again: a folder with
metrics but no intact checkpoint is refused, and the metrics are cut only back to a checkpoint it restores.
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
from typing import Optional

import jax
import numpy as np
from flax import serialization

from netm_jax import checkpoint, config_io, logger, sharding
from netm_jax.envs.scene import load_scene
from netm_jax.files import DiskFullError, is_disk_full, write_atomic
from netm_jax.gail import pipeline as gail_pipeline
from netm_jax.learner import NONFINITE
from netm_jax.logger import RunLogger, read_metrics
from netm_jax.progress import Progress
from netm_jax.run_folder_checks import check_room_for_run, check_run_dir, check_stops, prepare_run_dir
from netm_jax.run_lock import RunLock
from netm_jax.replay import resize as replay_resize
from netm_jax.train import initial_state, jit_init
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError


class NonFiniteError(RuntimeError):
    """Training met a NaN/inf; ``diagnostic`` says which seed, episode and quantity."""

    def __init__(self, diagnostic: dict):
        self.diagnostic = diagnostic
        super().__init__(
            f"non-finite {diagnostic['quantity']} in seed {diagnostic['seed']} at episode {diagnostic['episode']}; "
            f"last good checkpoint: episode {diagnostic['last_checkpoint_episode']}"
        )


def final_100(metrics: dict, tail: slice) -> dict:
    """Mean over the seeds' last-100 episodes, the spread of the seeds' own means, and those means
    (``per_seed``, what a study's intervals are drawn from)."""
    out = {}
    for k in ("reward", "accuracy", "safe_rate", "success"):
        per_seed = metrics[k][:, tail].mean(axis=1)
        out[k] = {
            "mean": float(per_seed.mean()),
            "std_over_seeds": float(per_seed.std()),
            "per_seed": per_seed.tolist(),
        }
    return out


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
        tracker=None,
    ):
        self.t_call = time.perf_counter()
        self.mngr, self.lock, self._started, self._made = None, None, None, None
        # Seconds of the set-up's two slow parts: NETM's pipeline (the expert's demonstrations, rolled and
        # compiled here) and the initial state (NETM's behaviour-cloned generator). The lockstep grid prints them.
        self.setup_parts = {}
        check_stops(stop_accuracy, stop_after)  # before the run folder is touched
        try:
            if resume:
                opened = self._open_resumed(out, devices, episodes, resume_at, wrap_init)
            else:
                opened = self._open_fresh(config, out, overwrite, devices, wrap_init)
            # ``tracker``: (run_dir, config dict) -> a tracker of the metrics rows (netm_jax/tracking.py). Made
            # here, so that one that fails to start (no network, no login) leaves the folder as a refusal does.
            track = tracker(opened[1], config_io.to_dict(opened[0])) if tracker is not None else None
        except BaseException:  # a refused resume or a full disk: what was opened is closed, nothing else changes
            if self.mngr is not None:
                self.mngr.close()
            if self._started is not None:  # a new run that never began: no config.json left to make --out "hold a run"
                (self._started / "config.json").unlink(missing_ok=True)
                shutil.rmtree(self._started / "checkpoints", ignore_errors=True)
            self._release_lock()
            raise
        self.config, self.run_dir, self.mesh, self.pipeline, self.done, self.ts, self.earlier = opened
        self.stop_accuracy, self.stop_after = stop_accuracy, stop_after
        self.log = RunLogger(self.run_dir, self.config.seeds, tracker=track)
        self.bar = Progress(
            self.config.episodes, enabled=progress, done=self.done, env_steps=self.done * self._steps_per_episode()
        )
        # interrupted: the signal (SIGINT, SIGTERM) that asked the run to stop at its next chunk boundary, 0 if none.
        self.last_ckpt, self.interrupted, self.nonfinite = self.done, 0, None
        self.t0 = time.perf_counter()

    def _steps_per_episode(self) -> int:
        c = self.config
        return c.env.episode_length * c.num_envs * c.seeds

    def _take_lock(self, run_dir: pathlib.Path, out: str) -> None:
        """The folder's lock, before anything in it changes; a folder made only to hold it goes on a refusal."""
        if not run_dir.exists():
            run_dir.mkdir(parents=True)
            self._made = run_dir
        self.lock = RunLock(run_dir, out)

    def _release_lock(self) -> None:
        if self.lock is not None:
            self.lock.release()
        if self._made is not None and not any(self._made.iterdir()):
            self._made.rmdir()

    def _open_fresh(self, config, out, overwrite, devices, wrap_init):
        """Everything that can refuse comes before the run folder is touched (with ``overwrite``, before the
        old run is deleted): the device count, the folder and its lock, the scene file (the env itself is
        built later, by the run), the demonstrations, the initial state and the disk's room for its checkpoints."""
        timed = functools.partial(_timed, self.setup_parts)
        mesh = sharding.seed_mesh(config.seeds, devices)
        run_dir = check_run_dir(out, overwrite)
        self._take_lock(run_dir, out)
        # MuJoCo's compile of the MJCF (milliseconds): a bad scene refused before anything is written.
        load_scene(config.env.scene_path, config.env.contacts, config.env.n_obstacles)
        pipeline = timed("demonstrations", gail_pipeline.for_run, config)
        ts = timed("initial_state", initial_state, config, pipeline, mesh, wrap_init)
        check_room_for_run(out, overwrite, state_bytes(ts), config.keep_checkpoints)
        run_dir = self._started = prepare_run_dir(out, overwrite)
        write_atomic(run_dir / "config.json", json.dumps(config_io.to_dict(config), indent=2))
        self.mngr = checkpoint.manager(run_dir, config.keep_checkpoints)
        self._made = None  # a run's folder now: kept whatever follows
        return config, run_dir, mesh, pipeline, 0, ts, 0.0

    def _open_resumed(self, out, devices, episodes, resume_at, wrap_init):
        """The saved config and the newest intact (or ``resume_at``'s) checkpoint. A folder with no checkpoint
        starts again from episode 0 (same config and seeds) only where it holds nothing a rerun would not
        write again: no metrics, no final agents."""
        timed = functools.partial(_timed, self.setup_parts)
        run_dir = check_run_dir(out, False, resume=True)
        self._take_lock(run_dir, out)
        config = config_io.read_run_config(run_dir)
        mesh = sharding.seed_mesh(config.seeds, devices)
        # A scene moved since: refused before the folder changes.
        load_scene(config.env.scene_path, config.env.contacts, config.env.n_obstacles)
        pipeline = timed("demonstrations", gail_pipeline.for_run, config)
        self.mngr = checkpoint.manager(run_dir, config.keep_checkpoints)
        # A longer run's template: its buffers hold what that many episodes store (TrainConfig.replay_allocated),
        # and the restore resizes the checkpoint's to them. A shorter one's are cut after the checks below.
        longer = config if episodes is None else config.replace(episodes=max(episodes, config.episodes))
        fresh = timed("initial_state", initial_state, longer, pipeline, mesh, wrap_init)
        done, ts = checkpoint.restore(self.mngr, fresh, resume_at, report=lambda line: print(line, file=sys.stderr))
        if ts is None:
            _refuse_without_checkpoint(run_dir, out)
            ts = fresh
            print(
                f"{out} has no checkpoint yet: starting it again from episode 0 (same config and seeds)",
                file=sys.stderr,
            )
        else:
            print(f"resuming {out} from episode {done}", file=sys.stderr)
        ts = sharding.place(ts, mesh)
        checkpoint.check_free_space(run_dir, state_bytes(ts), config.keep_checkpoints)  # before the folder changes
        if episodes is not None and episodes != config.episodes:
            if episodes < done:
                raise ConfigError(
                    f"episodes={episodes} is below the {done} episodes {out!r} has done: allowed >= {done}"
                )
            config = config.replace(episodes=episodes)
            if config.replay_allocated() != longer.replay_allocated():
                jitted, args = jit_init(config, pipeline, mesh)
                ts = sharding.place(replay_resize.resize(ts, jax.eval_shape(jitted, args)), mesh)
            write_atomic(run_dir / "config.json", json.dumps(config_io.to_dict(config), indent=2))
            print(f"{out}: run length now {episodes} episodes", file=sys.stderr)
        newer = checkpoint.discard_newer(self.mngr, done)
        if newer:
            print(
                f"{out}: deleted the checkpoints after episode {done} ({newer}): the run writes them again",
                file=sys.stderr,
            )
        checkpoint.truncate_metrics(run_dir, done)
        logger.rebuild_tensorboard(run_dir)  # its events past the checkpoint would show twice
        return config, run_dir, mesh, pipeline, done, ts, checkpoint.wall_at(run_dir, done)

    @contextlib.contextmanager
    def _writing(self, what: str, done: int, on_error=None):
        """A full disk during the block raised as one line (:class:`~netm_jax.files.DiskFullError`), after
        ``on_error()``; any other error as it is. Orbax's disk-full error is a ValueError, hence Exception."""
        try:
            yield
        except Exception as err:
            if on_error is not None:
                on_error()
            if not is_disk_full(err):
                raise
            raise DiskFullError(
                f"the disk under {self.run_dir} filled up while writing {what} at episode {done}; the last complete "
                f"checkpoint (episode {self.last_ckpt}) is kept: free some space, then "
                f"`netm-jax train --resume --out {self.run_dir}` continues from it"
            ) from None

    def save(self, done: int, ts) -> None:
        # A failed write's temporary folder goes, so that its space comes back.
        with self._writing("the checkpoint", done, on_error=lambda: checkpoint.discard_failed_write(self.mngr, done)):
            checkpoint.save(self.mngr, done, ts)
        self.last_ckpt = done
        if self.earlier is not None:  # the run's wall-clock to this checkpoint, for the call that resumes it
            with self._writing(checkpoint.WALL_FILE, done):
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
        write_atomic(self.run_dir / "diagnostic.json", json.dumps(diag, indent=2))
        self.nonfinite = diag
        print(
            f"non-finite {diag['quantity']} in seed {seed} at episode {diag['episode']}; stopped, "
            f"last good checkpoint: episode {self.last_ckpt} (see diagnostic.json)",
            file=sys.stderr,
        )
        return True

    def on_chunk(self, done: int, n: int, ts, metrics) -> bool:
        """Record the chunk that ended at episode ``done`` (``n`` episodes). True: stop here. A full disk
        raises :class:`~netm_jax.files.DiskFullError` with the last complete checkpoint kept."""
        metrics = {k: np.asarray(v) for k, v in metrics.items()}
        with self._writing("the metrics", done):
            self.log.write(done - n, metrics)
        if self._guard(done, n, metrics):
            return True
        self.ts, self.done = ts, done
        self.bar.update(done, done * self._steps_per_episode(), metrics)
        stop = bool(self.interrupted) or (self.stop_after is not None and done >= self.stop_after)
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
        """The metrics log and the checkpoint manager closed, then the lock released."""
        try:
            self.log.close()
            self.mngr.close()
        finally:
            self._release_lock()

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
            # The signal that stopped the run at a chunk boundary before its end ("SIGINT", "SIGTERM"), or None
            # (also where it came after the last episode: the run is complete).
            "interrupted": signal.Signals(self.interrupted).name
            if self.interrupted and self.done < config.episodes
            else None,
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
        :class:`NonFiniteError` instead when it stopped the run). Returns the summary. Before :meth:`close`,
        so that the lock covers these writes too."""
        wall = time.perf_counter() - self.t0
        if self.nonfinite is not None:
            raise NonFiniteError(self.nonfinite)
        summary = self._summary(wall)
        with self._writing("the final agents", self.done):
            write_atomic(self.run_dir / "agent.msgpack", serialization.to_bytes(jax.device_get(self.ts.agent)))
            write_atomic(self.run_dir / "summary.json", json.dumps(summary, indent=2))
        return summary


def _refuse_without_checkpoint(run_dir: pathlib.Path, out: str) -> None:
    """A resume with no checkpoint to restore would train from episode 0 and replace what the folder holds:
    refused where that is more than a config (a finished or merged run keeps its metrics, never its
    checkpoints)."""
    held = [n for n in ("agent.msgpack", "summary.json") if (run_dir / n).is_file()]
    if logger.has_metrics(run_dir) and logger.metrics_text(run_dir).strip():
        held.insert(0, "metrics" if not (run_dir / logger.ARCHIVED).is_file() else "archived metrics")
    if held:
        raise ConfigError(
            f"--resume: {out!r} holds {', '.join(held)} but no checkpoint to continue from (nothing was changed); "
            f"train its config again with `netm-jax train --config {out}/config.json --episodes N --out NEW_FOLDER`, "
            "or replace this run with --overwrite in place of --resume"
        )
