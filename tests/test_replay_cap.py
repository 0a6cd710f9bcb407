"""Buffers allocate what their run can store (TrainConfig.replay_allocated): the same results, bitwise, as the
configured capacity; a resumed run's buffers resized to its new length (netm_jax/replay/resize.py)."""

import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from netm_jax import host_loop
from netm_jax.replay import resize, ring_buffer, sum_tree
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError
from test_checkpoint import _cfg  # its tiny runs: replay capacity 100, episodes of 5 steps, 2 seeds

pytestmark = pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")


def _same(a: pathlib.Path, b: pathlib.Path):
    assert (a / "metrics.jsonl").read_text() == (b / "metrics.jsonl").read_text()
    assert (a / "agent.msgpack").read_bytes() == (b / "agent.msgpack").read_bytes()


def _full_allocation(monkeypatch):
    """Every buffer at the configured capacity, as before the cap."""
    monkeypatch.setattr(TrainConfig, "replay_allocated", lambda self: self.replay)


@pytest.fixture(scope="module")
def capped(tmp_path_factory):
    """4-episode runs of PER (a ring buffer and a sum-tree) and NTM (pools) as allocated now: 20 transitions a
    buffer, not 100."""
    out = {}
    for replay in ("per", "ntm"):
        assert _cfg(4, replay).replay_allocated().capacity == 20
        out[replay] = tmp_path_factory.mktemp(replay) / "run"
        host_loop.train(_cfg(4, replay), str(out[replay]), progress=False)
    return out


@pytest.mark.parametrize("replay", ["per", "ntm"])
def test_the_capped_buffers_give_the_full_allocations_run(capped, tmp_path, monkeypatch, replay):
    _full_allocation(monkeypatch)
    host_loop.train(_cfg(4, replay), str(tmp_path / "full"), progress=False)
    _same(tmp_path / "full", capped[replay])


@pytest.mark.parametrize("replay", ["per", "ntm"])
def test_a_checkpoint_of_the_full_allocation_resumes_into_the_capped_buffers(capped, tmp_path, monkeypatch, replay):
    with monkeypatch.context() as m:
        _full_allocation(m)
        host_loop.train(_cfg(4, replay), str(tmp_path / "r"), progress=False, stop_after=2)
    host_loop.train(None, str(tmp_path / "r"), progress=False, resume=True)
    _same(tmp_path / "r", capped[replay])


def test_a_run_resumed_shorter_cuts_its_buffers(tmp_path):
    host_loop.train(_cfg(3, "ntm"), str(tmp_path / "straight"), progress=False)
    host_loop.train(_cfg(4, "ntm"), str(tmp_path / "r"), progress=False, stop_after=2)
    host_loop.train(None, str(tmp_path / "r"), progress=False, resume=True, episodes=3)
    assert json.loads((tmp_path / "r" / "config.json").read_text())["episodes"] == 3
    _same(tmp_path / "r", tmp_path / "straight")  # NTM has no schedule that depends on the run's length


def test_the_memory_estimate_counts_the_allocation():
    long = _cfg(4, "uniform").replace(episodes=1000)
    assert long.replay_allocated().capacity == 100  # the configured capacity where the run stores more
    assert _cfg(4, "uniform").replay_bytes() * 5 == long.replay_bytes()


def _ring(capacity, n):
    buf = ring_buffer.init(capacity, {"x": jnp.zeros(2)})
    return ring_buffer.add(buf, {"x": jnp.arange(2 * n, dtype=jnp.float32).reshape(n, 2) + 1}) if n else buf


def test_resize_keeps_a_ring_buffers_items_and_writes_after_them():
    full = _ring(4, 4)  # full: its write position wrapped to 0
    grown = resize.resize(full, _ring(6, 0))
    assert grown.capacity == 6 and int(grown.insert) == 4 and int(grown.size) == 4
    np.testing.assert_array_equal(grown.data["x"][:4], full.data["x"])
    np.testing.assert_array_equal(grown.data["x"][4:], 0)
    np.testing.assert_array_equal(ring_buffer.add(grown, {"x": jnp.ones((1, 2))}).data["x"][4], 1)
    cut = resize.resize(_ring(8, 3), _ring(3, 0))
    assert cut.capacity == 3 and int(cut.insert) == 0
    np.testing.assert_array_equal(cut.data["x"], _ring(3, 3).data["x"])
    with pytest.raises(ConfigError, match="holds 4 transitions, more than this config's buffers of 3"):
        resize.resize(full, _ring(3, 0))


def test_resize_rebuilds_a_sum_tree_bitwise_as_one_of_that_size():
    rng = np.random.default_rng(0)
    pri = jnp.asarray(rng.uniform(0.1, 2.0, 5), jnp.float32)
    small = sum_tree.update(sum_tree.init(5), jnp.arange(5), pri)
    large = sum_tree.update(sum_tree.init(100), jnp.arange(5), pri)
    batched = jax.tree.map(lambda x: jnp.stack([x, x]), small)  # two seeds
    grown = resize.resize(batched, jax.tree.map(lambda x: jnp.stack([x, x]), sum_tree.init(100)))
    np.testing.assert_array_equal(grown.nodes[1], large.nodes)
    np.testing.assert_array_equal(resize.resize(large, sum_tree.init(5)).nodes, small.nodes)
    key = jax.random.PRNGKey(0)
    np.testing.assert_array_equal(
        sum_tree.sample_stratified(small, key, 64, 5), sum_tree.sample_stratified(large, key, 64, 5)
    )
    with pytest.raises(ConfigError, match="priorities beyond"):
        resize.resize(large, sum_tree.init(4))
