"""Exported policies: the NumPy actor gives the JAX actor's greedy actions, reads without JAX, and the
documented Gymnasium example runs."""

import functools
import pathlib
import re
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from netm_jax import agents, policy, trained
from netm_jax.agents.config import AgentConfig
from netm_jax.envs.config import EnvConfig
from netm_jax.train_config import TrainConfig

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "after_training.md"


def fresh_policy(algo: str, seeds: int, hidden=(16,), **env):
    """(agent module, agent states, their policy): ``seeds`` agents fresh from init, untrained."""
    config = TrainConfig(env=EnvConfig(**env), agent=AgentConfig(algo=algo, hidden=hidden), seeds=seeds)
    agent, e = agents.get(algo), config.env
    init = functools.partial(
        agent.init,
        obs_size=e.observation_size,
        action_size=e.action_size,
        config=config.agent,
        action_low=e.action_low,
        action_high=e.action_high,
    )
    states = jax.vmap(lambda k: init(k))(jax.random.split(jax.random.PRNGKey(0), seeds))
    return agent, states, trained.policy_of_states(config, states)


@pytest.mark.parametrize("algo", ["ddpg", "sac"])
def test_numpy_actor_equals_the_jax_actors_greedy_action(algo, tmp_path):
    agent, states, exported = fresh_policy(algo, 3, hidden=(32, 16))
    env = EnvConfig()
    path = exported.save(tmp_path / "p")
    assert path.name == "p.npz"
    pi = policy.load(path)
    obs = np.random.default_rng(1).normal(0.0, 0.3, (64, env.observation_size)).astype(np.float32)
    for s in range(3):
        state = jax.tree.map(lambda x: x[s], states)
        want = np.asarray(agent.act(state, jnp.asarray(obs), jax.random.PRNGKey(2), False))
        got = pi(obs, seed=s)
        np.testing.assert_allclose(got, want, atol=2e-6)
        assert np.all(got >= pi.action_low - 1e-7) and np.all(got <= pi.action_high + 1e-7)
        np.testing.assert_allclose(pi(obs[0], seed=s), want[0], atol=2e-6)  # one observation, no batch axis
    assert pi.seeds == 3 and pi.observation_size == 30 and pi.action_size == 3
    with pytest.raises(ValueError, match=r"seed must be in \[0, 2\], got 3"):
        pi(obs, seed=3)
    with pytest.raises(ValueError, match="obs must end in the observation size 30"):
        pi(obs[:, :12])


def test_a_file_that_is_no_policy_is_refused_in_one_line(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="is not a netm-jax policy file"):
        policy.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(2))
    with pytest.raises(ValueError, match="is not a netm-jax policy file"):
        policy.load(tmp_path / "other.npz")
    with pytest.raises(FileNotFoundError, match="netm-jax export RUN_DIR --out"):
        policy.load(tmp_path / "none.npz")


def test_the_observation_layout_covers_the_observation():
    for obstacle_obs in ("all", "nearest"):
        cfg = EnvConfig(obstacle_obs=obstacle_obs)
        starts = [start for _, start, _ in cfg.observation_layout]
        assert starts == list(range(0, cfg.observation_size, 3))
        assert sum(size for _, _, size in cfg.observation_layout) == cfg.observation_size


def test_policy_module_reads_a_file_without_jax(tmp_path):
    kernels = [np.zeros((2, 30, 4), np.float32), np.zeros((2, 4, 3), np.float32)]
    biases = [np.zeros((2, 4), np.float32), np.full((2, 3), 0.5, np.float32)]
    policy.save(tmp_path / "p.npz", kernels, biases, np.zeros(3), np.full(3, 0.1), {"algo": "ddpg"})
    code = (
        "import sys, numpy as np; from netm_jax import policy; "
        f"a = policy.load({str(tmp_path / 'p.npz')!r})(np.zeros(30)); "
        "assert 'jax' not in sys.modules and 'mujoco' not in sys.modules, sorted(sys.modules); print(a)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    np.testing.assert_allclose(np.array(out.strip()[1:-1].split(), float), 0.1 * np.tanh(0.5), rtol=1e-6)


def test_the_documented_gymnasium_example_runs(tmp_path, monkeypatch):
    """docs/after_training.md's example, as written, on a policy file of untrained actors."""
    fresh_policy("sac", 1)[2].save(tmp_path / "policy.npz")
    block = re.search(r"<!-- example: gymnasium -->\n```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(block, str(DOC), "exec"), namespace)
    assert namespace["steps"] == 100 and 0.0 <= namespace["info"]["accuracy"] <= 1.0
