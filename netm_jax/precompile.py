"""Compile a lockstep grid's programs in sibling processes while this one sets up its runs.

Before a lockstep grid's first chunk its host spends a minute or more on the runs' set-up (NETM's
demonstrations and behaviour-cloned generator) and NETM's GAIL pre-fill, and then as long again lowering
and compiling the training program. None of these programs needs the expert's demonstrations, only
their shapes: the learner episodes' program does not read them, and the GAIL pipeline's init (the
generator's behaviour cloning) and its round take them as data, padded to the most the expert could
give (``gail.demos.padded_episodes``; ``tests/test_precompile.py`` holds each lowered program equal for
two different sets). A process of its own has its own GIL (a thread of this one would take turns with
the set-up's Python tracing), and each program here gets one, so they compile side by side:

    chunk = Precompile(configs, "chunk", n_episodes=n)   # starts `python -m netm_jax.precompile` now
    init = Precompile(configs, "init", run=3)            # NETM run 3's init program; "round": its GAIL round
    ...                                                  # the runs' set-up and pre-fill, meanwhile
    episodes = calling_compiled(jitted, chunk)           # its program, loaded, where the state fits

The sibling builds the runs' learners with placeholder demonstrations of the real ones' padded
shape, lowers and compiles the program for the abstract arguments on this process's first device,
and writes the executable (``jax.experimental.serialize_executable``); ``get()`` waits for it and
loads it. Where the sibling fails, ``get()`` raises and the caller compiles as usual; where the
arguments' shapes differ (a NETM run whose demonstrations failed and fell back to NTM has no
GAIL state), :func:`calling_compiled` calls the jitted function instead. The sibling inherits the
environment (``XLA_FLAGS``, ``JAX_PLATFORMS``), so it compiles for the same flags; it does not
preallocate device memory.
"""

from __future__ import annotations

import json
import os
import pathlib
import pickle
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Sequence

import jax
import numpy as np
from jax.experimental import serialize_executable

from netm_jax import config_io, lockstep
from netm_jax.gail import pipeline as gail_pipeline
from netm_jax.gail.rounds import gail_parts, gail_rounds_program
from netm_jax.learner import make_learner
from netm_jax.train import jit_init, make_env

PROGRAMS = ("chunk", "init", "round")  # the learner episodes of all runs; one NETM run's init, its GAIL round


class Precompile:
    """Starts the sibling now; ``get()`` waits for it and returns the loaded program (``static``, ``shapes``,
    ``get`` and ``get_times`` are what :func:`calling_compiled` reads).

    ``program``: "chunk", the lockstep program of all ``configs`` for ``n_episodes`` a call; "init",
    run ``run``'s init over its seeds (``train.jit_init``); "round", run ``run``'s GAIL round, one a
    call (``gail.rounds.gail_rounds_program``)."""

    def __init__(self, configs: Sequence, program: str = "chunk", n_episodes: int = 1, run: int = 0):
        if program not in PROGRAMS:
            raise ValueError(f"precompile: program {program!r}: expected one of {PROGRAMS}")
        self.program = program if program == "chunk" else f"{program} of run {run}"
        self.static = {"chunk": (n_episodes,), "init": (), "round": (1,)}[program]
        self.shapes = None  # the arguments' abstract values the sibling compiled for, once get() has loaded them
        self.times: dict = {}
        self._loaded = None
        self._error = None  # the sibling's failure, raised again by a later get()
        self._dir = pathlib.Path(tempfile.mkdtemp(prefix="netm-precompile-"))
        spec = {
            "configs": [config_io.to_dict(c) for c in configs],
            "program": program,
            "n_episodes": n_episodes,
            "run": run,
        }
        (self._dir / "spec.json").write_text(json.dumps(spec))
        env = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}  # it compiles; the parent holds the memory
        self._log = open(self._dir / "stderr.log", "wb")
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "netm_jax.precompile", str(self._dir)],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=self._log,
        )

    def get(self):
        if self._error is not None:
            raise self._error
        if self._loaded is None:
            t0 = time.perf_counter()
            rc = self._proc.wait()
            self._log.close()
            self.times.setdefault("waited_s", time.perf_counter() - t0)
            out = self._dir / "program.pkl"
            if rc != 0 or not out.is_file():
                tail = (self._dir / "stderr.log").read_text(errors="replace").strip().splitlines()[-5:]
                self.close()
                self._error = RuntimeError(
                    f"precompile ({self.program}): the sibling process exited with {rc}: " + " | ".join(tail)
                )
                raise self._error
            self._loaded, self.shapes, times = load_program(out)  # shapes: checked at each call
            self.times.update(times)
            self.close()
        return self._loaded

    def get_times(self) -> dict:
        self.get()
        return self.times

    def close(self):
        """Stop the sibling if it still runs (the caller stopped early) and remove its folder."""
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        self._log.close()
        shutil.rmtree(self._dir, ignore_errors=True)


def save_program(compiled, shapes, times: dict, path: pathlib.Path) -> None:
    """Write ``compiled`` (for the abstract arguments ``shapes``, on this process's first device) with its
    ``times`` to ``path``, whole or not at all: a reader never sees half a file."""
    payload, in_tree, out_tree = serialize_executable.serialize(compiled)
    leaves, treedef = jax.tree.flatten(shapes)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(
            (payload, in_tree, out_tree, times, ([(x.shape, x.dtype.name, x.weak_type) for x in leaves], treedef)), f
        )
    tmp.rename(path)


def load_program(path: pathlib.Path):
    """(the loaded program, the abstract arguments it was compiled for, its times with ``load_s``) from a
    file of :func:`save_program`, on this process's first device."""
    with open(path, "rb") as f:
        payload, in_tree, out_tree, times, (leaves, treedef) = pickle.load(f)
    t0 = time.perf_counter()
    # On the first device alone, where it was compiled: by default jax loads it for all of the backend's
    # devices, and on a host of several (GPUs, or forced CPU devices) the call fails with "Expected args to
    # execute_sharded_on_local_devices to have 2 shards".
    loaded = serialize_executable.deserialize_and_load(payload, in_tree, out_tree, execution_devices=jax.devices()[:1])
    return loaded, on_first_device(leaves, treedef), {**times, "load_s": time.perf_counter() - t0}


def on_first_device(leaves, treedef):
    """Abstract values, from ``(shape, dtype name, weak type)`` leaves, placed on this process's first device."""
    device = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    return jax.tree.unflatten(treedef, [jax.ShapeDtypeStruct(s, d, weak_type=w, sharding=device) for s, d, w in leaves])


def placeholder_shapes(init):
    """``init()``'s abstract values on this process's first device, as the parent's state has them."""
    leaves, treedef = jax.tree.flatten(jax.eval_shape(init))
    return on_first_device([(x.shape, x.dtype.name, x.weak_type) for x in leaves], treedef)


def build(configs, program: str = "chunk", n_episodes: int = 1, run: int = 0):
    """(jitted function, abstract arguments, static arguments) of one program of ``configs``
    (:class:`Precompile`'s), NETM's pipelines built on placeholder demonstrations."""
    if program == "chunk":
        env = make_env(configs[0])
        learners = [
            make_learner(c, env.observation_size, gail_pipeline.for_run(c, placeholder_demos=True)) for c in configs
        ]
        init, run_fn = lockstep.make_lockstep(configs, env=env, learners=learners)
        return lockstep.jit_run(run_fn), placeholder_shapes(init), (n_episodes,)
    config = configs[run]
    pipeline = gail_pipeline.for_run(config, placeholder_demos=True)
    jitted_init, args = jit_init(config, pipeline)
    if program == "init":
        return jitted_init, placeholder_shapes(lambda: args), ()
    rounds = gail_rounds_program(make_learner(config, config.env.observation_size, pipeline))
    return rounds, placeholder_shapes(lambda: gail_parts(jitted_init(args))), (1,)


def main(folder: str) -> None:
    d = pathlib.Path(folder)
    spec = json.loads((d / "spec.json").read_text())
    configs = [config_io.from_dict(c) for c in spec["configs"]]
    t0 = time.perf_counter()
    jitted, shapes, static = build(configs, spec["program"], spec["n_episodes"], spec["run"])
    lowered = jitted.lower(shapes, *static)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    times = {"lower_s": t1 - t0, "compile_s": time.perf_counter() - t1}
    save_program(compiled, shapes, times, d / "program.pkl")


def abstract(tree):
    """``tree``'s leaves as ``jax.ShapeDtypeStruct`` (shape, dtype, weak type, sharding): what a
    lowering needs, and no reference to buffers that a donating call may delete meanwhile."""

    def one(x):
        return jax.ShapeDtypeStruct(
            np.shape(x), x.dtype, sharding=getattr(x, "sharding", None), weak_type=getattr(x, "weak_type", False)
        )

    return jax.tree.map(one, tree)


def mismatch(state, shapes) -> str | None:
    """Where ``state`` differs from the abstract ``shapes`` a program was compiled for: the first
    leaf's path with both abstract values, or the tree structures; None where they match."""
    if jax.tree.structure(state) != jax.tree.structure(shapes):
        return f"tree structure {jax.tree.structure(state)} against {jax.tree.structure(shapes)}"
    for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(abstract(state)), jax.tree.leaves(shapes)):
        if a != b:
            return f"leaf {jax.tree_util.keystr(path)}: {a} against {b}"
    return None


def wrapper(sibling, log=None):
    """``wrap(jitted)``: :func:`calling_compiled` of ``jitted`` and ``sibling``, labelled with its program
    (what ``train.initial_state`` and the GAIL rounds take); None without a sibling."""
    if sibling is None:
        return None
    return lambda jitted: calling_compiled(jitted, sibling, log=log, label=f"precompile ({sibling.program})")


def calling_compiled(jitted, ahead, log=None, label: str = "precompile"):
    """``f(state, *static)`` that calls ``ahead``'s compiled program where the static arguments and
    the state's shapes, dtypes and shardings are the ones it was compiled for, and ``jitted``
    (compiling as usual) otherwise: a compiled program refuses any other input.

    ``log`` (a function of one line): at the first call, whether the compiled program was used
    (with its lower, compile and wait seconds) or why not, and at the first later call that does
    not use it, why: a fallback compiles the program a second time, which is invisible otherwise.
    ``ahead``: a :class:`Precompile` (anything with ``static``, ``shapes``, ``get`` and ``get_times``).
    Where its ``get`` raises (the sibling process failed), ``log`` says so and ``jitted`` serves every call."""
    said = {"first": False, "fallback": False, "failed": False}

    def call(state, *static):
        if (
            static != ahead.static or said["failed"]
        ):  # another block length (a shorter last block): no program was compiled for it
            return jitted(state, *static)
        try:
            ahead.get()  # waits for it; loads a sibling's program (and its shapes)
        except Exception as e:  # (any failure of the compile: compile here instead, as without it)
            said["failed"] = True
            if log is not None:
                log(f"{label}: failed, the jitted function compiles instead: {e}")
            return jitted(state, *static)
        why = mismatch(state, ahead.shapes)
        if log is not None and not said["first"]:
            said["first"], said["fallback"] = True, why is not None
            log(
                f"{label}: used (" + ", ".join(f"{k} {v:.1f}" for k, v in ahead.get_times().items()) + ")"
                if why is None
                else f"{label}: NOT used at the first call, the jitted function compiles again: {why}"
            )
        elif log is not None and why is not None and not said["fallback"]:
            said["fallback"] = True
            log(f"{label}: a later call does not use it, the jitted function compiles: {why}")
        return ahead.get()(state) if why is None else jitted(state, *static)

    return call


if __name__ == "__main__":
    from netm_jax.xla_flags import apply_cpu_flags

    apply_cpu_flags()
    main(sys.argv[1])
