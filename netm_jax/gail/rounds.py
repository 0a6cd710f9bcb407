"""NETM's GAIL rounds on a training state: the round program, its schedule, and the pre-fill of M_e.

    rounds = jit_gail_rounds(learner, mesh)            # rounds(ts, n) -> (ts, generator success (seeds, n))
    ts, report = prefill_expert_pool(config, learner, ts, run_dir, rounds=rounds)

A round reads and writes two parts of the training state, the GAIL state and M_e
(:func:`gail_parts`); the jitted round takes those alone, so NETM runs of one pipeline (a lockstep
grid's NETM-DDPG and NETM-SAC) lower to the same program, and with JAX's persistent compilation
cache on the second is read from the cache instead of compiled again. The host loop calls it with
one round a call, for the pre-fill and after every ``gail.every`` learner episodes, so it compiles
once a run.
"""

from __future__ import annotations

import json
import pathlib
import sys
import time
from typing import Optional

import jax
import numpy as np

from netm_jax import sharding
from netm_jax.files import write_atomic


class PrefillError(RuntimeError):
    """GAIL's pre-fill of M_e fell short of its target within its round budget."""


def gail_every(config, pipeline) -> int:
    """Learner episodes between GAIL rounds during training (0: none)."""
    return config.gail.every if pipeline is not None else 0


def gail_parts(ts):
    """What a GAIL round reads and writes: (the GAIL state, M_e)."""
    return ts.gail, ts.replay.pools[0]


def with_gail_parts(ts, parts):
    g, expert_pool = parts
    return ts.replace(gail=g, replay=ts.replay.replace(pools=(expert_pool, *ts.replay.pools[1:])))


def gail_round(learner, ts):
    """One GAIL round on the whole training state."""
    return with_gail_parts(ts, learner.gail_round_parts(*gail_parts(ts)))


def gail_rounds(learner):
    """``rounds(parts, n) -> (parts, generator success of each round (n,))``: n rounds on
    ``parts = gail_parts(ts)``, whatever the learner."""

    def rounds(parts, n: int):
        def one(parts, _):
            parts = learner.gail_round_parts(*parts)
            return parts, parts[0].stats["generator_success"]

        return jax.lax.scan(one, parts, None, length=n)

    return rounds


def gail_rounds_program(learner, mesh=None):
    """:func:`gail_rounds` jitted over the seeds, ``n`` static, the parts donated: the program
    :func:`jit_gail_rounds` calls, and the one ``netm_jax.precompile`` compiles ahead."""
    return sharding.jit_chunk(gail_rounds(learner), mesh)


def on_state(program):
    """``rounds(ts, n) -> (ts, generator success (seeds, n))`` from a program of :func:`gail_rounds_program`'s
    form (it, or one compiled elsewhere): the parts taken out of the state and put back."""

    def rounds(ts, n: int):
        parts, success = program(gail_parts(ts), n)
        return with_gail_parts(ts, parts), success

    return rounds


def jit_gail_rounds(learner, mesh=None):
    """``rounds(ts, n) -> (ts, generator success (seeds, n))``: :func:`gail_rounds` jitted over the seeds."""
    return on_state(gail_rounds_program(learner, mesh))


def _prefill_report(config, ts, target: int, done: int, success, sizes, t0: float) -> dict:
    g = config.gail
    return {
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


def prefill_expert_pool(
    config,
    learner,
    ts,
    run_dir: Optional[pathlib.Path] = None,
    progress: bool = True,
    rounds_per_call: int = 5,
    mesh=None,
    rounds=None,
    should_stop=None,
):
    """Run GAIL rounds (jitted, vmapped over seeds) until every seed's M_e holds ``gail.prefill``
    transitions, or ``gail.prefill_max_rounds`` rounds have run. Writes ``gail_prefill.json``.
    ``should_stop()``, asked after each round: true (a signal came) returns at once, with no report.
    ``rounds``: the jitted round call (:func:`jit_gail_rounds`) training goes on to use, so it
    compiles once; built from ``learner`` when not given. A progress line every ``rounds_per_call`` rounds.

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
        if should_stop is not None and should_stop():
            return ts, None
        if progress and (done % rounds_per_call == 0 or sizes.min() >= target):
            print(
                f"gail pre-fill: round {done} | M_e {int(sizes.min()):,}/{target:,} (least-filled seed) | "
                f"generator success {100 * float(np.mean(success[-rounds_per_call:])):.0f}%",
                file=sys.stderr,
            )
    report = _prefill_report(
        config, ts, target, done, np.concatenate(success, axis=1), sizes, t0
    )  # success: (seeds, rounds)
    if run_dir is not None:
        write_atomic(run_dir / "gail_prefill.json", json.dumps(report, indent=2))
    if not report["reached"]:
        msg = (
            f"GAIL pre-fill: after {done} rounds (gail.prefill_max_rounds) M_e holds {sizes.tolist()} of {target} "
            f"transitions; the generator succeeded in {100 * report['generator_success_mean']:.1f}% of its episodes"
        )
        if g.fallback != "ntm":
            raise PrefillError(
                msg + " (raise gail.prefill_max_rounds, or set gail.fallback=ntm to train on what there is)"
            )
        print(f"warning: {msg}; gail.fallback='ntm': training on with what M_e holds", file=sys.stderr)
    return ts, report
