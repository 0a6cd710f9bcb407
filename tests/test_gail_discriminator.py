"""The GAIL discriminator against hand-written formulas, its config's refusals, and behaviour cloning (the
generator's warm start)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from netm_jax import agents
from netm_jax.gail import discriminator
from netm_jax.agents.config import AgentConfig
from netm_jax.gail.config import GailConfig
from netm_jax.validation import ConfigError


# -- discriminator --------------------------------------------------------------------------


def test_discriminator_loss_and_reward_match_hand_formulas():
    d = discriminator.init(jax.random.PRNGKey(0), 2, 1, discriminator.DiscConfig(hidden=(4, 4)))
    pos = (jnp.array([[0.1, 0.2], [0.3, -0.1]]), jnp.array([[0.05], [-0.02]]))
    neg = (jnp.array([[1.0, 0.0]]), jnp.array([[0.1]]))
    lp = np.asarray(discriminator.logit(d, d.params, *pos))
    ln = np.asarray(discriminator.logit(d, d.params, *neg))

    def sig(x):
        return 1 / (1 + np.exp(-x))

    want = -np.mean(np.log(sig(lp))) - np.mean(np.log(1 - sig(ln)))
    total, bce = discriminator.loss(d, d.params, pos, neg)
    assert np.isclose(float(bce), want, rtol=1e-5) and np.isclose(float(total), want, rtol=1e-5)
    assert np.allclose(discriminator.reward(d, *pos), -np.log(1 - sig(lp)), rtol=1e-5)
    assert np.allclose(discriminator.probability(d, *pos), sig(lp), rtol=1e-5)


def test_gradient_penalty_matches_finite_differences():
    cfg = discriminator.DiscConfig(hidden=(4, 4), grad_penalty=10.0)
    d = discriminator.init(jax.random.PRNGKey(1), 2, 1, cfg)
    pos = (jnp.array([[0.1, 0.2]]), jnp.array([[0.05]]))
    neg = (jnp.array([[0.4, -0.3]]), jnp.array([[-0.1]]))
    key = jax.random.PRNGKey(2)
    eps = float(jax.random.uniform(key, (1, 1))[0, 0])
    x = np.concatenate(
        [
            eps * np.asarray(pos[0]) + (1 - eps) * np.asarray(neg[0]),
            eps * np.asarray(pos[1]) + (1 - eps) * np.asarray(neg[1]),
        ],
        -1,
    )[0]

    def f(v):
        return float(
            discriminator.logit(
                d, d.params, jnp.asarray(v[None, :2], jnp.float32), jnp.asarray(v[None, 2:], jnp.float32)
            )[0]
        )

    h = 1e-3
    grad = np.array([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(3)])
    total, bce = discriminator.loss(d, d.params, pos, neg, key)
    assert np.isclose(float(total - bce), 10.0 * (np.linalg.norm(grad) - 1.0) ** 2, rtol=1e-2)


def test_discriminator_learns_to_separate_two_distributions():
    key = jax.random.PRNGKey(0)
    k1, k2, k3 = jax.random.split(key, 3)
    d = discriminator.init(k1, 4, 2, discriminator.DiscConfig(hidden=(32, 32), lr=3e-3))

    def batch(k, shift):
        ko, ka = jax.random.split(k)
        return jax.random.normal(ko, (128, 4)) * 0.3 + shift, jax.random.normal(ka, (128, 2)) * 0.3 + shift

    @jax.jit
    def step(d, k):
        kp, kn = jax.random.split(k)
        return discriminator.update(d, batch(kp, 0.5), batch(kn, -0.5))

    for k in jax.random.split(k2, 300):
        d, info = step(d, k)
    kp, kn = jax.random.split(k3)
    acc_pos, acc_neg = discriminator.accuracy(d, batch(kp, 0.5), batch(kn, -0.5))  # fresh samples
    assert acc_pos > 0.97 and acc_neg > 0.97
    assert float(info["disc_bce"]) < 0.15


def test_bad_discriminator_config():
    with pytest.raises(ConfigError, match="three-layer"):
        discriminator.DiscConfig(hidden=(8,))
    with pytest.raises(ConfigError, match="gail.grad_penalty"):
        GailConfig(grad_penalty=-1.0)
    with pytest.raises(ConfigError, match="gail.fallback"):
        GailConfig(fallback="ignore")
    with pytest.raises(ConfigError, match="gail.generator_bc_lr"):
        GailConfig(generator_bc_lr=-1.0)
    with pytest.raises(ConfigError, match="gail.generator_init_alpha"):
        GailConfig(generator_init_alpha=0.0)
    with pytest.raises(ConfigError, match="gail.generator_algo"):
        GailConfig(generator_algo="td3")


# -- behaviour cloning -----------------------------------------------------------------------


@pytest.mark.parametrize("algo", ["ddpg", "sac"])
def test_behaviour_cloning_fits_a_linear_expert(algo):
    agent = agents.get(algo)
    cfg = AgentConfig(algo=algo, hidden=(32, 32))
    low, high = -0.1 * jnp.ones(2), 0.1 * jnp.ones(2)
    state = agent.init(jax.random.PRNGKey(0), 4, 2, cfg, low, high)
    obs = jax.random.uniform(jax.random.PRNGKey(1), (512, 4), minval=-1, maxval=1)
    expert = 0.08 * jnp.tanh(obs[:, :2] - obs[:, 2:])  # inside the box
    before = float(agent.bc_loss(state, state.actor_params, obs, expert))
    step = jax.jit(lambda s: agent.behaviour_clone(s, obs, expert, 1e-3))
    for _ in range(500):
        state, loss = step(state)
    greedy = agent.act(state, obs, jax.random.PRNGKey(2), False)
    assert float(loss) < before
    assert float(jnp.sqrt(jnp.mean((greedy - expert) ** 2))) < 0.01  # m, over a spread of 0.1


def test_ddpg_bc_loss_is_the_mean_squared_error_in_the_unit_box():
    from netm_jax.agents import ddpg

    state = ddpg.init(
        jax.random.PRNGKey(0), 3, 2, AgentConfig(algo="ddpg", hidden=(8,)), -0.1 * jnp.ones(2), 0.1 * jnp.ones(2)
    )
    obs, act = jnp.ones((4, 3)), 0.05 * jnp.ones((4, 2))
    pred = ddpg._nets(state.config, 2)[0].apply(state.actor_params, obs)
    assert np.isclose(
        float(ddpg.bc_loss(state, state.actor_params, obs, act)), float(jnp.mean((pred - 0.5) ** 2)), rtol=1e-6
    )


# -- experience filter and M_e ---------------------------------------------------------------
