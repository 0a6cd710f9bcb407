"""Compile a jitted program in a background thread while the host does other work.

A lockstep grid spends a minute or more compiling its one training program (benchmarks/NOTES.md,
session 15: about 84 s on an H200), and before its first call it spends another minute on NETM's
GAIL pre-fill, which does not need that program. XLA's compile releases Python's GIL, so the two
can overlap: :class:`CompileAhead` lowers and compiles the program for the shapes of the state it
will be called with, in a daemon thread, and :func:`calling_compiled` calls the result where the
static arguments and the state's shapes match (the jitted function elsewhere). Used by
``runner.train_lockstep(compile_ahead=True)``, off by default: the lowering is Python work that
holds the GIL, and on an H200 the pre-fill beside it slowed by more than the overlap hid
(``benchmarks/results/compile_ahead_ab_h200.md``: 243.7 s to the first chunk's end against 197.2 s).
"""

from __future__ import annotations

import threading
import time

import jax
import numpy as np


def abstract(tree):
    """``tree``'s leaves as ``jax.ShapeDtypeStruct`` (shape, dtype, weak type, sharding): what a
    lowering needs, and no reference to buffers that a donating call may delete meanwhile."""

    def one(x):
        return jax.ShapeDtypeStruct(np.shape(x), x.dtype, sharding=getattr(x, "sharding", None), weak_type=getattr(x, "weak_type", False))

    return jax.tree.map(one, tree)


class CompileAhead:
    """``jitted.lower(state, *static).compile()``, started now in a daemon thread (a Ctrl-C or an
    error in the caller does not wait for it). ``get()`` waits and returns the compiled program;
    an error of the compile is raised there, in the caller's thread."""

    def __init__(self, jitted, state, *static):
        self.static = static
        self.shapes = abstract(state)
        self._out: dict = {}
        self.times: dict = {}  # lower_s, compile_s (in the thread), waited_s (get's join): where an overlap went

        def work():
            try:
                t0 = time.perf_counter()
                lowered = jitted.lower(self.shapes, *static)
                t1 = time.perf_counter()
                self._out["compiled"] = lowered.compile()
                self.times.update(lower_s=t1 - t0, compile_s=time.perf_counter() - t1)
            except BaseException as e:  # noqa: BLE001  (re-raised by get, in the caller's thread)
                self._out["error"] = e

        self._thread = threading.Thread(target=work, name="netm-compile-ahead", daemon=True)
        self._thread.start()

    def get_times(self) -> dict:
        """``times`` once the compile is done (``get`` waits for it and fills in waited_s)."""
        self.get()
        return self.times

    def get(self):
        t0 = time.perf_counter()
        self._thread.join()
        self.times.setdefault("waited_s", time.perf_counter() - t0)
        if "error" in self._out:
            raise self._out["error"]
        return self._out["compiled"]


def mismatch(state, shapes) -> str | None:
    """Where ``state`` differs from the abstract ``shapes`` a program was compiled for: the first
    leaf's path with both abstract values, or the tree structures; None where they match."""
    if jax.tree.structure(state) != jax.tree.structure(shapes):
        return f"tree structure {jax.tree.structure(state)} against {jax.tree.structure(shapes)}"
    for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(abstract(state)), jax.tree.leaves(shapes)):
        if a != b:
            return f"leaf {jax.tree_util.keystr(path)}: {a} against {b}"
    return None


def calling_compiled(jitted, ahead: CompileAhead, log=None, label: str = "compile-ahead"):
    """``f(state, *static)`` that calls ``ahead``'s compiled program where the static arguments and
    the state's shapes, dtypes and shardings are the ones it was compiled for, and ``jitted``
    (compiling as usual) otherwise: a compiled program refuses any other input.

    ``log`` (a function of one line): at the first call, whether the compiled program was used
    (with its lower, compile and wait seconds) or why not, and at the first later call that does
    not use it, why: a fallback compiles the program a second time, which is invisible otherwise.
    ``ahead``: anything with ``static``, ``shapes``, ``get`` and ``get_times`` (also
    :class:`netm_jax.precompile.Precompile`, ``label`` "precompile"). Where its ``get`` raises (the
    compile, or the sibling process, failed), ``log`` says so and ``jitted`` serves every call."""
    said = {"first": False, "fallback": False, "failed": False}

    def call(state, *static):
        if static != ahead.static or said["failed"]:  # another block length (a shorter last block): no program was compiled for it
            return jitted(state, *static)
        try:
            ahead.get()  # waits for it; loads a sibling's program (and its shapes)
        except Exception as e:  # noqa: BLE001  (any failure of the compile: compile here instead, as without it)
            said["failed"] = True
            if log is not None:
                log(f"{label}: failed, the jitted function compiles instead: {e}")
            return jitted(state, *static)
        why = mismatch(state, ahead.shapes)
        if log is not None and not said["first"]:
            said["first"], said["fallback"] = True, why is not None
            log(f"{label}: used (" + ", ".join(f"{k} {v:.1f}" for k, v in ahead.get_times().items()) + ")" if why is None
                else f"{label}: NOT used at the first call, the jitted function compiles again: {why}")  # fmt: skip
        elif log is not None and why is not None and not said["fallback"]:
            said["fallback"] = True
            log(f"{label}: a later call does not use it, the jitted function compiles: {why}")
        return ahead.get()(state) if why is None else jitted(state, *static)

    return call


__all__ = ["CompileAhead", "abstract", "calling_compiled", "mismatch"]
