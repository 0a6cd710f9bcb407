"""PER's sum-tree, the episode cache and pools, and NTM's learned pool weights."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from netm_jax.replay import ReplayConfig, make, ntm, per, pools, ring_buffer, sum_tree
from netm_jax.replay.base import EpisodeEnd
from netm_jax.train_config import TrainConfig
from netm_jax.validation import ConfigError


def test_find_equals_a_brute_force_cumulative_search():
    rng = np.random.default_rng(0)
    p = rng.uniform(0.0, 2.0, 37).astype(np.float32)
    p[[3, 10]] = 0.0  # zero-priority items are never found
    tree = sum_tree.build(jnp.asarray(p))
    masses = rng.uniform(0, float(tree.total), 5000).astype(np.float32)
    ours = np.asarray(sum_tree.find(tree, jnp.asarray(masses)))
    brute = np.searchsorted(np.cumsum(p.astype(np.float64)), masses, side="right")
    agree = ours == brute
    # Disagreements may only sit on float32 rounding at interval edges.
    assert agree.mean() > 0.999 and not np.isin(ours, [3, 10]).any()


def test_stratified_sampling_frequencies_match_priorities():
    rng = np.random.default_rng(1)
    p = rng.uniform(0.1, 3.0, 20).astype(np.float32)
    tree = sum_tree.build(jnp.asarray(p))
    draw = jax.jit(lambda k: sum_tree.sample_stratified(tree, k, 64, 20))
    idx = np.concatenate([np.asarray(draw(k)) for k in jax.random.split(jax.random.PRNGKey(0), 400)])
    counts = np.bincount(idx, minlength=20)
    expected = p / p.sum() * idx.size
    assert stats.chisquare(counts, expected).pvalue > 1e-3


def test_tree_stays_exact_after_a_million_updates():
    cap, batch, steps = 1000, 64, 1_000_000 // 64

    @jax.jit
    def run(key):
        def body(tree, k):
            k1, k2 = jax.random.split(k)
            idx = jax.random.randint(k1, (batch,), 0, cap)
            return sum_tree.update(tree, idx, jax.random.uniform(k2, (batch,), maxval=10.0)), None

        return jax.lax.scan(body, sum_tree.init(cap), jax.random.split(key, steps))[0]

    tree = run(jax.random.PRNGKey(0))
    fresh = sum_tree.build(sum_tree.leaves(tree, cap))
    assert np.array_equal(np.asarray(tree.nodes), np.asarray(fresh.nodes))
    leaves = np.asarray(sum_tree.leaves(tree, cap), np.float64)
    assert np.isclose(float(tree.total), leaves.sum(), rtol=1e-5)


def test_per_weights_and_priorities_by_hand():
    mech = per.make(capacity=4, alpha=0.5, beta=0.4, eps=0.01, total_samples=10)
    s = mech.init(jnp.zeros(()))
    s = mech.add_step(s, jnp.arange(4, dtype=jnp.float32))
    assert np.allclose(sum_tree.leaves(s.tree, 4), 1.0)  # all at the max priority (1)^alpha
    td = jnp.array([0.99, 3.99, 8.99, 15.99])  # |td| + eps = 1, 4, 9, 16 -> p = 1, 2, 3, 4
    s = mech.after_update(s, jnp.arange(4), {"td_error": -td}, True)
    assert np.allclose(sum_tree.leaves(s.tree, 4), [1, 2, 3, 4], atol=1e-5)
    assert np.isclose(s.max_priority, 16.0)
    s2, batch, w, idx = mech.sample(s, jax.random.PRNGKey(0), 4)
    probs = np.array([1, 2, 3, 4])[np.asarray(idx)] / 10
    hand = (4 * probs) ** -0.4
    assert np.allclose(w, hand / hand.max(), rtol=1e-5)
    assert np.array_equal(batch, np.asarray(idx, np.float32))
    # A discarded update (warm-up) leaves the priorities alone; beta anneals toward 1.
    s3 = mech.after_update(s2, idx, {"td_error": jnp.zeros(4)}, False)
    assert np.array_equal(s3.tree.nodes, s2.tree.nodes)
    assert np.isclose(per.beta_at(0.4, 5, 10), 0.7) and per.beta_at(0.4, 50, 10) == 1.0
    # A new item enters at the highest priority seen: 16^0.5 = 4.
    s4 = mech.add_step(s3, jnp.ones(1))
    assert np.isclose(sum_tree.leaves(s4.tree, 4)[0], 4.0)


def test_cache_routes_whole_episodes_to_the_right_pool():
    cache = pools.cache_init(2, 4, jnp.zeros(()))
    for t in range(4):
        cache = pools.cache_add(cache, jnp.array([10.0 + t, 20.0 + t]))  # env 0: 10..13, env 1: 20..23
    succ, fail = ring_buffer.init(6, jnp.zeros(())), ring_buffer.init(6, jnp.zeros(()))
    cache, succ, fail = pools.route_episode(cache, jnp.array([True, False]), succ, fail)
    assert int(cache.t) == 0
    assert np.array_equal(succ.data[: int(succ.size)], [10, 11, 12, 13])
    assert np.array_equal(fail.data[: int(fail.size)], [20, 21, 22, 23])


def test_expert_pool_fills_to_capacity_and_evicts_oldest_first():
    mech, _ = ntm.make(capacity=8, num_envs=1, episode_length=3, expert=True, expert_capacity=5)
    s = mech.init(jnp.zeros(()))
    s = ntm.add_expert_episode(s, jnp.arange(4, dtype=jnp.float32))
    s = ntm.add_expert_episode(s, jnp.arange(4, 7, dtype=jnp.float32))  # 7 items into 5 slots
    pool = s.pools[0]
    assert int(pool.size) == 5
    assert sorted(np.asarray(pool.data).tolist()) == [2, 3, 4, 5, 6]  # 0 and 1 went first
    s = ntm.add_expert_episode(s, jnp.array([7.0, 8.0, 9.0]), jnp.array([True, False, True]))
    assert sorted(np.asarray(s.pools[0].data).tolist()) == [4, 5, 6, 7, 9]


def test_pool_masking():
    w = pools.masked_weights(jnp.array([0.5, 0.3, 0.2]), jnp.array([0, 10, 5]))
    assert np.allclose(w, [0.0, 0.6, 0.4])
    assert np.allclose(pools.masked_weights(jnp.array([1.0, 0.0]), jnp.array([0, 3])), [0.0, 1.0])
    assert np.allclose(pools.masked_weights(jnp.array([0.5, 0.5]), jnp.array([0, 0])), [0.0, 0.0])
    a = ring_buffer.add(ring_buffer.init(4, jnp.zeros(())), jnp.array([1.0, 1.0]))
    b = ring_buffer.add(ring_buffer.init(4, jnp.zeros(())), jnp.array([2.0]))
    batch, choice = pools.sample_pools((a, b), jnp.array([0.0, 1.0]), jax.random.PRNGKey(0), 32)
    assert (np.asarray(batch) == 2.0).all() and (np.asarray(choice) == 1).all()


def test_weight_network_learns_to_prefer_the_better_pool():
    """A bandit: the episode return is the share of slots drawn from pool 0 (plus noise)."""
    mech, weight_update = ntm.make(capacity=16, num_envs=1, episode_length=4, expert=False, lr=0.05)
    s = mech.init(jnp.zeros(()))
    s = s.replace(pools=tuple(ring_buffer.add(p, jnp.ones(3)) for p in s.pools))

    @jax.jit
    def episode(s, key):
        k_s, k_n = jax.random.split(key)
        choices = []
        for k in jax.random.split(k_s, 8):
            s, _, _, choice = mech.sample(s, k, 16)
            s = mech.after_update(s, choice, {}, True)
            choices.append(choice)
        ret = jnp.mean(jnp.concatenate(choices) == 0) + 0.05 * jax.random.normal(k_n)
        return weight_update(s, ret)

    alpha0 = []
    for k in jax.random.split(jax.random.PRNGKey(0), 300):
        s = episode(s, k)
        alpha0.append(float(s.last_weights[0]))
    assert np.isclose(alpha0[0], 0.5, atol=1e-6)
    assert np.mean(alpha0[-20:]) > 0.8


def test_ntm_end_episode_routes_and_logs():
    mech = make(ReplayConfig(name="ntm", capacity=10), num_envs=2, episode_length=2)
    s = mech.init(jnp.zeros(2))
    for t in range(2):
        s = mech.add_step(s, jnp.full((2, 2), float(t)))
    s = mech.end_episode(
        s, EpisodeEnd(success=jnp.array([True, False]), episode_return=jnp.array([1.0, 2.0]), actor_loss=jnp.zeros(2))
    )
    st = mech.stats(s)
    assert int(st["pool_success_size"]) == 2 and int(st["pool_failure_size"]) == 2 and int(st["replay_size"]) == 4


def test_fixed_pool_weights_are_sampled_and_never_learned():
    """The fixed-ratio ablation: slots follow the given proportions (an empty pool still drops
    out and the rest renormalise) and the weight network does not move."""
    mech = make(
        ReplayConfig(name="netm", capacity=16, expert_capacity=16, pool_weights=(2, 1, 1)), num_envs=1, episode_length=4
    )
    s = mech.init(jnp.zeros(()))
    s = s.replace(pools=tuple(ring_buffer.add(p, jnp.ones(3)) for p in s.pools))
    params0 = s.params
    s, _, _, choice = mech.sample(s, jax.random.PRNGKey(0), 40_000)
    counts = np.bincount(np.asarray(choice), minlength=3)
    assert stats.chisquare(counts, 40_000 * np.array([0.5, 0.25, 0.25])).pvalue > 1e-3
    s = mech.after_update(s, choice, {}, True)
    s = mech.end_episode(
        s, EpisodeEnd(success=jnp.array([True]), episode_return=jnp.array([5.0]), actor_loss=jnp.zeros(1))
    )
    s = mech.end_episode(
        s, EpisodeEnd(success=jnp.array([False]), episode_return=jnp.array([-5.0]), actor_loss=jnp.zeros(1))
    )
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(params0), jax.tree.leaves(s.params)))
    assert np.allclose(mech.stats(s)["alpha_expert"], 0.5)
    empty_expert = s.replace(pools=(ring_buffer.init(16, jnp.zeros(())), *s.pools[1:]))
    _, _, _, choice = mech.sample(empty_expert, jax.random.PRNGKey(1), 1000)
    assert (np.asarray(choice) > 0).all()


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"name": "uniform", "pool_weights": (1.0,)}, "replay.pool_weights is for ntm and netm"),
        ({"name": "ntm", "pool_weights": (1, 2, 3)}, r"must hold 2 numbers \(success, failure\) for ntm, got 3"),
        ({"name": "netm", "pool_weights": (0, 0, 0)}, "must not all be 0"),
        ({"name": "netm", "pool_weights": (1, -1, 0)}, r"replay.pool_weights\[1\]=-1"),
        ({"alpha_per": 1.5}, r"replay.alpha_per=1.5 is out of range: allowed in \[0.0, 1.0\]"),
        ({"beta": -0.1}, "replay.beta=-0.1"),
        ({"capacity": 0}, "replay.capacity=0"),
        ({"name": "pr"}, "did you mean 'per'"),
    ],
)
def test_bad_replay_configs(kw, message):
    with pytest.raises(ConfigError, match=message):
        ReplayConfig(**kw)


def test_memory_is_estimated_before_allocating():
    # (2 pools x 5e7 + cache 100 + M_e 1e4 + GAIL's generator buffer 1e5, positives 5e4, generator
    # cache 1,600 and padded demonstrations 2e4) transitions x 65 float32 x 3 seeds = 78.2e9 bytes = 72.8 GiB.
    with pytest.raises(ConfigError, match=r"replay.capacity=50000000 needs 72.8 GiB for 3 seeds"):
        TrainConfig(replay=ReplayConfig(name="netm", capacity=50_000_000), episodes=500_000)  # a run that fills it
    # NETM holds two pools, the expert pool, the cache and GAIL's buffers (151,600 transitions) and
    # its demonstrations, padded to gail.demo_episodes = 200 episodes of 100 steps.
    uni = TrainConfig(replay=ReplayConfig(name="uniform"), episodes=10_000).replay_bytes()  # 1e6 transitions stored
    netm = TrainConfig(replay=ReplayConfig(name="netm"), episodes=10_000).replay_bytes()
    assert np.isclose(netm / uni, (2e6 + 100 + 10_000 + 151_600 + 20_000) / 1e6)
    # The count made without JAX is the ring buffer's own of a Transition's leaves.
    from netm_jax.replay.ring_buffer import nbytes

    obs = np.zeros(30, np.float32)
    example = (obs, np.zeros(3, np.float32), np.float32(0), obs, np.float32(0))
    assert uni == 3 * nbytes(1_000_000, example)
