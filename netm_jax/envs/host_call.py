"""A NumPy function called from inside a jitted program, its arrays handed over as they are.

``jax.pure_callback`` puts every argument on the CPU device as a ``jax.Array`` before it calls the
function, and turns every result back with ``np.asarray`` (``jax/_src/callback.py``,
``pure_callback_impl``). On a 2-core CPU a callback that returns its one array costs 114 us that way
against 9 us without, and one of six arrays in and out 339 us against 30 us: the CPU backend's
env step at one state (its physics callback has six of each) took 0.64 ms against 0.28 ms, and the
jitted training loop at one agent ran 1.41x as fast without (docs/performance.md).

:func:`host_call` binds a primitive of its own whose lowering is the one ``pure_callback``'s uses,
``emit_python_callback``, with the NumPy function itself as the callback: XLA's buffers come in as
NumPy arrays and the results go back as the function returns them. Under ``vmap`` it behaves as
``pure_callback(..., vmap_method="broadcast_all")``: every argument gets the batch axis in front
(broadcast where it had none) and the function is called once for the whole batch, which it must
handle (its results have the batch in front too). Like ``pure_callback`` it is pure (unused results
may be dropped, calls may be merged or repeated) and has no derivative.

``emit_python_callback`` and ``_callback_op_sharding`` (how a callback runs under ``shard_map``) are
private to jax. Where either is missing or takes other arguments (another jax version),
:func:`host_call` is ``jax.pure_callback`` with ``vmap_method="broadcast_all"``: the same results,
slower; :data:`FAST` says which one this process has.
"""

from __future__ import annotations

import inspect
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np


def _private_api():
    """jax's callback lowering pieces, or None where this jax has them otherwise."""
    try:
        from jax._src import core
        from jax._src.callback import _callback_op_sharding, emit_python_callback
        from jax._src.interpreters import batching, mlir
    except ImportError:
        return None
    wanted = {
        "ctx",
        "callback",
        "token",
        "operands",
        "operand_avals",
        "result_avals",
        "has_side_effect",
        "returns_token",
        "sharding",
    }
    if not wanted <= set(inspect.signature(emit_python_callback).parameters):
        return None
    if list(inspect.signature(_callback_op_sharding).parameters) != ["axis_context", "sharding", "avals_out"]:
        return None
    return core, batching, mlir, emit_python_callback, _callback_op_sharding


_API = _private_api()
FAST = _API is not None  # whether host_call bypasses pure_callback's device_put in this process


def _as_shapes(result_shape_dtypes) -> tuple:
    return tuple((tuple(int(n) for n in s.shape), np.dtype(s.dtype)) for s in result_shape_dtypes)


if FAST:
    _core, _batching, _mlir, _emit_python_callback, _callback_op_sharding = _API

    host_call_p = _core.Primitive("netm_host_call")
    host_call_p.multiple_results = True

    def _abstract_eval(*avals, fn, shapes):
        return [_core.ShapedArray(shape, dtype) for shape, dtype in shapes]

    def _checked(fn, shapes):
        def call(*args):
            out = tuple(fn(*args))
            if len(out) != len(shapes):
                raise RuntimeError(
                    f"host_call: {getattr(fn, '__name__', fn)} returned {len(out)} arrays, {len(shapes)} were declared"
                )
            return tuple(np.asarray(x, dtype) for x, (_, dtype) in zip(out, shapes))

        return call

    def _impl(*args, fn, shapes):  # outside jit: call it
        out = _checked(fn, shapes)(*(np.asarray(a) for a in args))
        return [jnp.asarray(x) for x in out]

    def _lowering(ctx, *args, fn, shapes):
        sharding = _callback_op_sharding(ctx.module_context.axis_context, None, ctx.avals_out)
        out, _, _ = _emit_python_callback(
            ctx,
            _checked(fn, shapes),
            None,
            list(args),
            ctx.avals_in,
            ctx.avals_out,
            has_side_effect=False,
            returns_token=False,
            sharding=sharding,
        )
        return out

    def _batch(args, dims, *, fn, shapes):
        """``vmap_method="broadcast_all"``: the batch axis in front of every argument, one call for all."""
        size = next(a.shape[d] for a, d in zip(args, dims) if d is not None)
        args = [
            jnp.broadcast_to(a, (size,) + a.shape) if d is None else jnp.moveaxis(a, d, 0) for a, d in zip(args, dims)
        ]
        out = host_call_p.bind(*args, fn=fn, shapes=tuple(((size,) + shape, dtype) for shape, dtype in shapes))
        return out, [0] * len(out)

    host_call_p.def_impl(_impl)
    host_call_p.def_abstract_eval(_abstract_eval)
    # Not cacheable, as pure_callback's: the lowered module holds a pointer to this very callback.
    _mlir.register_lowering(host_call_p, _lowering, cacheable=False)
    _batching.primitive_batchers[host_call_p] = _batch


def host_call(fn: Callable, result_shape_dtypes: Sequence[jax.ShapeDtypeStruct], *args):
    """``fn(*arrays) -> tuple of arrays`` called with NumPy arrays from jitted code; returns a tuple of
    arrays shaped as ``result_shape_dtypes`` says (a sequence of ``jax.ShapeDtypeStruct``)."""
    if not FAST:
        return tuple(jax.pure_callback(fn, tuple(result_shape_dtypes), *args, vmap_method="broadcast_all"))
    return tuple(host_call_p.bind(*(jnp.asarray(a) for a in args), fn=fn, shapes=_as_shapes(result_shape_dtypes)))
