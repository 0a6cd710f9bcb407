"""The ring buffer against a Python list model (hypothesis), and the uniform mechanism."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from netm_jax.replay import ReplayConfig, make, ring_buffer

_add = jax.jit(ring_buffer.add)


@settings(max_examples=60, deadline=None)
@given(capacity=st.integers(1, 9), chunks=st.lists(st.integers(1, 4), min_size=1, max_size=12))
def test_ring_buffer_matches_a_list_model(capacity, chunks):
    buf = ring_buffer.init(capacity, {"x": jnp.zeros((), jnp.int32), "v": jnp.zeros(2)})
    model: list[int] = []
    counter = 0
    for n in chunks:
        items = np.arange(counter, counter + n)
        counter += n
        buf = ring_buffer.add(
            buf, {"x": jnp.asarray(items, jnp.int32), "v": jnp.asarray(np.stack([items, -items], 1), jnp.float32)}
        )
        model = (model + list(items))[-capacity:]
        held = np.asarray(buf.data["x"])[: int(buf.size)]
        assert int(buf.size) == len(model)
        assert sorted(held.tolist()) == sorted(model)  # exactly the newest `capacity` items
        assert np.array_equal(np.asarray(buf.data["v"])[: int(buf.size), 0], held)
    # The next write goes over the oldest item.
    if int(buf.size) == capacity:
        oldest = min(model)
        pos = int(np.where(np.asarray(buf.data["x"]) == oldest)[0][0])
        assert pos == int(buf.insert)


def test_sampling_is_uniform_over_held_items():
    buf = ring_buffer.init(10, jnp.zeros((), jnp.int32))
    buf = _add(buf, jnp.arange(6, dtype=jnp.int32))
    items, idx = jax.jit(ring_buffer.sample, static_argnums=2)(buf, jax.random.PRNGKey(0), 60000)
    counts = np.bincount(np.asarray(items), minlength=10)
    assert counts[6:].sum() == 0
    assert np.allclose(counts[:6] / 60000, 1 / 6, atol=0.01)


def test_empty_buffer_samples_without_failing():
    buf = ring_buffer.init(4, jnp.zeros(3))
    items, idx = ring_buffer.sample(buf, jax.random.PRNGKey(0), 8)
    assert items.shape == (8, 3) and (np.asarray(idx) == 0).all()


def test_uniform_mechanism_interface():
    mech = make(ReplayConfig(capacity=5))
    state = mech.init(jnp.zeros(2))
    state = mech.add_step(state, jnp.ones((3, 2)))
    state = mech.end_episode(state, None)
    state, batch, weights, info = mech.sample(state, jax.random.PRNGKey(0), 4)
    assert batch.shape == (4, 2) and np.array_equal(weights, np.ones(4))
    assert int(mech.stats(mech.after_update(state, info, {}, True))["replay_size"]) == 3


def test_nbytes_is_known_before_allocating():
    example = (jnp.zeros(30), jnp.zeros(3), jnp.zeros(()), jnp.zeros(30), jnp.zeros(()))
    assert ring_buffer.nbytes(1_000_000, example) == 1_000_000 * 65 * 4
