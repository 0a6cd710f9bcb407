"""docs/extending.md's examples, as written: a fifth replay mechanism and a third reward, each one file and its
registration, trained with on the CPU backend; each checked against what it says it does."""

import pathlib
import re
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "extending.md"


def _block(marker: str) -> str:
    return re.search(rf"<!-- {marker} -->\n```python\n(.*?)```", DOC.read_text(), re.S).group(1)


@pytest.fixture(scope="module")
def plugins(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plugins")
    for name in ("recent_replay.py", "sparse_reward.py"):
        (folder / name).write_text(_block(f"file: {name}"))
    sys.path.insert(0, str(folder))
    import recent_replay
    import sparse_reward

    yield recent_replay, sparse_reward
    sys.path.remove(str(folder))


def test_the_recent_replay_draws_from_the_newest_items_only(plugins):
    recent, _ = plugins
    from netm_jax.replay import ReplayConfig, make

    mech = make(ReplayConfig(name="recent", capacity=8000))
    state = mech.init(jnp.zeros(()))
    state = mech.add_step(state, jnp.arange(7000, dtype=jnp.float32))
    _, batch, weights, _ = mech.sample(state, jax.random.PRNGKey(0), 4096)
    assert float(batch.min()) >= 7000 - recent.WINDOW and float(batch.max()) == 6999.0
    assert np.all(np.asarray(weights) == 1.0) and int(mech.stats(state)["replay_size"]) == recent.WINDOW


def test_the_sparse_reward_by_hand(plugins):
    from netm_jax import rewards
    from netm_jax.reward_config import RewardConfig

    cfg = RewardConfig(name="sparse")
    v = jnp.zeros(3)
    for d_target, d_obstacle, want in [(0.01, 0.2, 0.0), (0.3, 0.2, -1.0), (0.3, -0.01, -1.0 - cfg.c2)]:
        r, terms = rewards.reward(cfg, jnp.float32(d_target), jnp.float32(d_target), jnp.float32(d_obstacle), v, v)
        assert float(r) == pytest.approx(want) and set(terms) == set(rewards.TERMS)
        assert float(terms["velocity"]) == 0.0


def test_the_documented_training_runs(plugins, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(_block("example: train"), str(DOC), "exec"), namespace)
    summary = namespace["summary"]
    assert summary["episodes"] == 2 and summary["seeds"] == 2
    assert (tmp_path / "runs" / "recent-sparse" / "config.json").is_file()


def test_a_built_in_name_cannot_be_registered_again_and_bad_terms_are_named():
    from netm_jax import replay, rewards
    from netm_jax.reward_config import RewardConfig

    with pytest.raises(ValueError, match="replay 'per' is built in"):
        replay.register("per", lambda *a: None)
    with pytest.raises(ValueError, match="reward 'gsr' is built in"):
        rewards.register("gsr", lambda *a: None)
    rewards.register("odd", lambda cfg, *a: (jnp.float32(0), {"bonus": jnp.float32(1)}))
    with pytest.raises(ValueError, match=r"returns terms \['bonus'\]; a reward's terms are some of"):
        rewards.reward(RewardConfig(name="odd"), *(jnp.float32(0),) * 3, jnp.zeros(3), jnp.zeros(3))
