"""envs/host_call.py: a NumPy function called from jitted code gets NumPy arrays and gives what
jax.pure_callback(..., vmap_method="broadcast_all") gives, under jit, vmap (nested, any axis) and scan."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from netm_jax.envs import host_call as hc

SEEN = []


def _affine(x, y):
    """Batched as broadcast_all hands it over: any leading axes, x (..., 3) and y (..., 2)."""
    SEEN.append((type(x), type(y), np.shape(x), np.shape(y)))
    return 2.0 * x + 1.0, np.sum(x, axis=-1, keepdims=True) * y


SHAPES = (jax.ShapeDtypeStruct((3,), jnp.float32), jax.ShapeDtypeStruct((2,), jnp.float32))


def _reference(x, y):
    return 2.0 * x + 1.0, np.sum(x, axis=-1, keepdims=True) * y


def _pure(x, y):
    return jax.pure_callback(_affine, SHAPES, x, y, vmap_method="broadcast_all")


def test_this_jax_has_the_fast_path():
    # jax 0.10 and 0.11 (the pinned range) have emit_python_callback as host_call uses it; without it
    # host_call still works, through pure_callback, but the CPU loop's env step is 2.3x slower.
    assert hc.FAST, "host_call fell back to jax.pure_callback: jax._src.callback changed (see envs/host_call.py)"


def test_jitted_call_gets_numpy_arrays_and_returns_the_functions_results():
    x, y = jnp.arange(3.0), jnp.array([1.0, -2.0])
    SEEN.clear()
    got = jax.jit(lambda x, y: hc.host_call(_affine, SHAPES, x, y))(x, y)
    assert all(t is np.ndarray for t in SEEN[0][:2])  # not jax.Arrays: no device_put on the way in
    for g, r in zip(got, _reference(np.asarray(x), np.asarray(y))):
        np.testing.assert_allclose(g, r)
        assert g.dtype == jnp.float32
    eager = hc.host_call(_affine, SHAPES, x, y)  # outside jit too
    for g, r in zip(eager, got):
        np.testing.assert_allclose(g, r)


@pytest.mark.parametrize("fast", [True, False], ids=["host_call", "fallback"])
def test_vmap_is_broadcast_all_and_matches_pure_callback(fast, monkeypatch):
    monkeypatch.setattr(hc, "FAST", hc.FAST and fast)
    x = jnp.arange(24.0).reshape(2, 4, 3)  # two nested batch axes
    y = jnp.array([0.5, -1.0])  # unbatched: broadcast to the batch

    def f(x, y):
        return hc.host_call(_affine, SHAPES, x, y)

    def g(x, y):
        return _pure(x, y)

    SEEN.clear()
    got = jax.jit(jax.vmap(jax.vmap(f, in_axes=(0, None)), in_axes=(0, None)))(x, y)
    if hc.FAST:
        assert SEEN[-1][2:] == ((2, 4, 3), (2, 4, 2))  # one call for the whole batch, y broadcast
    ref = jax.jit(jax.vmap(jax.vmap(g, in_axes=(0, None)), in_axes=(0, None)))(x, y)
    for a, b in zip(got, ref):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b)
    # A batch axis that is not in front, inside a scan.
    xt = jnp.moveaxis(x[0], 0, 1)  # (3, 4): the batch on axis 1
    got = jax.jit(
        lambda xt: jax.lax.scan(lambda c, _: (c, jax.vmap(f, in_axes=(1, None))(xt, y)), 0, None, length=2)[1]
    )(xt)
    for i in range(4):
        r = _reference(np.asarray(xt[:, i]), np.asarray(y))
        for a, b in zip(got, r):
            np.testing.assert_allclose(a[:, i], np.broadcast_to(b, (2,) + b.shape))


def test_a_function_returning_the_wrong_number_of_arrays_is_named():
    if not hc.FAST:
        pytest.skip("the fallback is pure_callback's own check")
    with pytest.raises(Exception, match="host_call: .*returned 1 arrays, 2 were declared"):
        jax.block_until_ready(jax.jit(lambda x: hc.host_call(lambda x: (x,), SHAPES, x))(jnp.zeros(3)))
