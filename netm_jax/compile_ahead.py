"""Compile a jitted program in a background thread while the host does other work.

A lockstep grid spends a minute or more compiling its one training program (benchmarks/NOTES.md,
session 15: about 84 s on an H200), and before its first call it spends another minute on NETM's
GAIL pre-fill, which does not need that program. XLA's compile releases Python's GIL, so the two
can overlap: :class:`CompileAhead` lowers and compiles the program for the shapes of the state it
will be called with, in a daemon thread, and :func:`calling_compiled` calls the result where the
static arguments and the state's shapes match (the jitted function elsewhere). Used by
``runner.train`` and ``runner.train_lockstep`` for the MJX training program.
"""

from __future__ import annotations

import threading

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

        def work():
            try:
                self._out["compiled"] = jitted.lower(self.shapes, *static).compile()
            except BaseException as e:  # noqa: BLE001  (re-raised by get, in the caller's thread)
                self._out["error"] = e

        self._thread = threading.Thread(target=work, name="netm-compile-ahead", daemon=True)
        self._thread.start()

    def get(self):
        self._thread.join()
        if "error" in self._out:
            raise self._out["error"]
        return self._out["compiled"]


def calling_compiled(jitted, ahead: CompileAhead):
    """``f(state, *static)`` that calls ``ahead``'s compiled program where the static arguments and
    the state's shapes, dtypes and shardings are the ones it was compiled for, and ``jitted``
    (compiling as usual) otherwise: a compiled program refuses any other input."""

    def call(state, *static):
        same = static == ahead.static and jax.tree.structure(state) == jax.tree.structure(ahead.shapes) and all(
            a == b for a, b in zip(jax.tree.leaves(abstract(state)), jax.tree.leaves(ahead.shapes)))
        return ahead.get()(state) if same else jitted(state, *static)

    return call


__all__ = ["CompileAhead", "abstract", "calling_compiled"]
