"""The thin host loop: one run's jitted chunks of episodes, stepped from the host into its run folder.

    summary = host_loop.train(config, "runs/sac-static")

The data flow: the config gives the env and the learner (:mod:`netm_jax.learner`), the learner the
jitted chunk program (:mod:`netm_jax.train`); this loop calls it chunk by chunk (:mod:`netm_jax.chunks`)
and hands each chunk's state and metrics to the run folder (:mod:`netm_jax.run_folder`: metrics,
guard, progress, checkpoints). How the episodes of a chunk are stepped depends on the backend: the
MJX backend runs each chunk as ``jit(vmap(...))`` programs over the seeds; the CPU backend either steps
MuJoCo C from Python (``cpu_loop="host"``) or runs the same chunks around its jittable env
(``cpu_loop="jit"``; :mod:`netm_jax.cpu_loop`). NETM's pre-fill of M_e comes first
(:mod:`netm_jax.gail.rounds`). Ctrl-C or SIGTERM stops at the next chunk boundary with a checkpoint.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from typing import Optional

from netm_jax import chunks, cpu_loop, sharding
from netm_jax.gail.rounds import gail_every, jit_gail_rounds, prefill_expert_pool
from netm_jax.learner import make_learner
from netm_jax.run_folder import RunFolder
from netm_jax.train import make_episodes
from netm_jax.train_config import TrainConfig


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # Ctrl-C, and what a cluster scheduler sends before preemption


class Interrupted(KeyboardInterrupt):
    """A signal stopped the run where no checkpoint could be written: a second signal (abort), or one during
    NETM's pre-fill, which a resume runs again. ``signum``: the signal; the shell's status is 128 + it."""

    def __init__(self, signum: int, message: str):
        self.signum = signum
        super().__init__(message)


@contextlib.contextmanager
def stop_on_signals(folders):
    """SIGINT (Ctrl-C) or SIGTERM once: every run finishes its chunk, writes a checkpoint and stops, its
    folders' ``interrupted`` set to the signal; a second one aborts (:class:`Interrupted`)."""

    def interrupt(signum, frame):
        name = signal.Signals(signum).name
        if folders[0].interrupted:
            raise Interrupted(signum, f"aborted by a second {name}; the last complete checkpoint is kept")
        for f in folders:
            f.interrupted = signum
        print(f"{name}: finishing this chunk, then writing a checkpoint (send it again to abort)", file=sys.stderr)

    previous = {s: signal.signal(s, interrupt) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def run_episodes(config: TrainConfig, on_chunk, ts, done: int, pipeline=None, mesh=None, learner=None, rounds=None):
    """Episodes ``done`` to ``config.episodes`` from state ``ts``, ``on_chunk(done, n, ts, metrics)`` after each
    chunk (stops where it returns true), NETM's GAIL round (``rounds``) after every ``gail.every`` episodes;
    the backend's loop (module docstring). Returns the final state."""
    learner = make_learner(config, config.env.observation_size, pipeline) if learner is None else learner
    if config.env.backend == "cpu" and config.cpu_loop == "host":
        return cpu_loop.run_host(config, on_chunk, ts, done, pipeline, mesh, learner, rounds)
    saw = None
    if config.env.backend == "mjx":
        episodes = sharding.jit_chunk(make_episodes(config, pipeline=pipeline, learner=learner)[1], mesh)
    else:
        episodes, schedule = cpu_loop.jit_episodes(config, ts, done, pipeline, mesh, learner)

        def saw(metrics):
            schedule.saw(metrics["replay_size"])

    return chunks.run_chunks(config, episodes, rounds, gail_every(config, pipeline), on_chunk, ts, done, saw)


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
    resume_at: Optional[int] = None,
    tracker=None,
) -> dict:
    """Train ``config.seeds`` agents side by side and write the run folder. Returns the summary.

    With ``resume`` the run in ``out`` continues from its latest complete checkpoint, under the
    config saved there (``config`` is then ignored). Ctrl-C or SIGTERM (the summary's ``interrupted``
    names it), or reaching ``stop_after`` episodes (for runs split across calls), stops at the next
    chunk boundary with a checkpoint; ``--resume`` then continues it. ``devices``: how many local devices the seeds
    are split over (None or 0: all that divide the seeds evenly; results do not depend on it).
    ``episodes`` (with ``resume``): a new length for the run, at least the episodes it has done; a
    finished run continues to it as if it had been started with that length (PER's beta anneal,
    the one schedule that depends on the length, then follows the new length from there).
    ``resume_at``: the checkpoint a resume continues from (default: the newest intact one).
    ``tracker``: (run_dir, config dict) -> a tracker that gets every metrics row too (netm_jax/tracking.py).
    """
    folder = RunFolder(
        config,
        out,
        overwrite,
        resume,
        devices,
        episodes,
        progress,
        stop_accuracy,
        stop_after,
        resume_at,
        tracker=tracker,
    )
    config, pipeline = folder.config, folder.pipeline
    try:
        with stop_on_signals([folder]):
            # One learner for the pre-fill and the loop, and one jitted GAIL round for both: it compiles once.
            learner = make_learner(config, config.env.observation_size, pipeline)
            rounds = jit_gail_rounds(learner, folder.mesh) if pipeline is not None else None
            if pipeline is not None and folder.done == 0:
                folder.ts, _ = prefill_expert_pool(
                    config,
                    learner,
                    folder.ts,
                    folder.run_dir,
                    progress,
                    mesh=folder.mesh,
                    rounds=rounds,
                    should_stop=lambda: folder.interrupted,
                )
                if folder.interrupted:
                    raise Interrupted(
                        folder.interrupted,
                        "stopped during NETM's GAIL pre-fill, before the first checkpoint; --resume runs it again",
                    )
            if folder.done < config.episodes:
                run_episodes(config, folder.on_chunk, folder.ts, folder.done, pipeline, folder.mesh, learner, rounds)
            return folder.finish()
    finally:
        folder.close()
