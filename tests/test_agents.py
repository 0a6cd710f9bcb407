"""DDPG and SAC losses against hand-written formulas on tiny fixed inputs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from netm_jax import agents
from netm_jax.agents import ddpg, sac
from netm_jax.agents.base import Transition, soft_update
from netm_jax.agents.config import AgentConfig
from netm_jax.agents.networks import GaussianActor
from netm_jax.validation import ConfigError

OBS, ACT, B = 4, 3, 5
LOW, HIGH = -0.1 * jnp.ones(ACT), 0.1 * jnp.ones(ACT)


def _batch(seed=0):
    r = np.random.default_rng(seed)
    return Transition(
        obs=jnp.asarray(r.normal(size=(B, OBS)), jnp.float32),
        action=jnp.asarray(r.uniform(-0.1, 0.1, (B, ACT)), jnp.float32),
        reward=jnp.asarray(r.normal(size=B), jnp.float32),
        next_obs=jnp.asarray(r.normal(size=(B, OBS)), jnp.float32),
        terminal=jnp.asarray([0, 0, 1, 0, 0], jnp.float32),
    )


def _mlp(params, x):
    """A hand-written forward pass of networks.MLP from its parameter dict."""
    layers = params["params"]["MLP_0"]
    n = len(layers)
    for i in range(n):
        x = x @ layers[f"Dense_{i}"]["kernel"] + layers[f"Dense_{i}"]["bias"]
        if i < n - 1:
            x = np.maximum(x, 0.0)
    return x


def test_ddpg_losses_match_hand_formulas():
    cfg = AgentConfig(algo="ddpg", hidden=(8, 8), gamma=0.9)
    st = ddpg.init(jax.random.PRNGKey(0), OBS, ACT, cfg, LOW, HIGH)
    b = _batch()
    w = jnp.asarray([1.0, 0.5, 2.0, 1.0, 0.0])
    c_loss, a_loss, td = ddpg.losses(st, st.actor_params, st.critic_params, b, w)

    def q(p, o, a):
        return _mlp(p, np.concatenate([o, a], -1))[:, 0]

    def mu(p, o):
        return np.tanh(_mlp(p, o))

    a_unit = np.asarray(b.action) / 0.1
    y = np.asarray(b.reward) + 0.9 * (1 - np.asarray(b.terminal)) * q(
        st.target_critic_params, b.next_obs, mu(st.target_actor_params, b.next_obs)
    )
    qa = q(st.critic_params, b.obs, a_unit)
    assert np.allclose(c_loss, np.mean(np.asarray(w) * (qa - y) ** 2), rtol=1e-5)
    assert np.allclose(td, y - qa, atol=1e-5)
    assert np.allclose(a_loss, -np.mean(q(st.critic_params, b.obs, mu(st.actor_params, b.obs))), rtol=1e-5)


def test_sac_losses_match_hand_formulas():
    cfg = AgentConfig(algo="sac", hidden=(8,), gamma=0.95, init_alpha=0.3)
    st = sac.init(jax.random.PRNGKey(1), OBS, ACT, cfg, LOW, HIGH)
    b = _batch(1)
    w = jnp.ones(B)
    key = jax.random.PRNGKey(7)
    c_loss, a_loss, al_loss, td, logp = sac.losses(st, st.actor_params, st.critic_params, st.log_alpha, b, w, key)
    k_next, k_pi = jax.random.split(key)

    def policy(params, o, k):
        out = _mlp(params, np.asarray(o))
        mean, log_std = out[:, :ACT], np.clip(out[:, ACT:], -5, 2)
        eps = np.asarray(jax.random.normal(k, mean.shape))
        u = mean + np.exp(log_std) * eps
        gauss = -0.5 * (eps**2 + 2 * log_std + np.log(2 * np.pi))
        return np.tanh(u), np.sum(gauss - np.log(1 - np.tanh(u) ** 2), -1)

    def q(params, i, o, a):
        p = jax.tree.map(lambda x: np.asarray(x)[i], params)
        return _mlp(p, np.concatenate([o, a], -1))[:, 0]

    alpha = 0.3
    a2, lp2 = policy(st.actor_params, b.next_obs, k_next)
    nq = np.minimum(q(st.target_critic_params, 0, b.next_obs, a2), q(st.target_critic_params, 1, b.next_obs, a2))
    y = np.asarray(b.reward) + 0.95 * (1 - np.asarray(b.terminal)) * (nq - alpha * lp2)
    a_unit = np.asarray(b.action) / 0.1
    q0, q1 = q(st.critic_params, 0, b.obs, a_unit), q(st.critic_params, 1, b.obs, a_unit)
    assert np.allclose(c_loss, np.mean((q0 - y) ** 2) + np.mean((q1 - y) ** 2), rtol=1e-4)
    api, lpi = policy(st.actor_params, b.obs, k_pi)
    qpi = np.minimum(q(st.critic_params, 0, b.obs, api), q(st.critic_params, 1, b.obs, api))
    assert np.allclose(logp, lpi, atol=1e-3)
    assert np.allclose(a_loss, np.mean(alpha * lpi - qpi), rtol=1e-4, atol=1e-4)
    assert np.allclose(al_loss, -np.mean(np.log(alpha) * (lpi - ACT)), rtol=1e-4)
    assert np.allclose(td, y - 0.5 * (q0 + q1), atol=1e-4)
    # backup_entropy=False: the same target without the entropy term; the actor's and temperature's losses unchanged.
    st_nb = st.replace(config=AgentConfig(algo="sac", hidden=(8,), gamma=0.95, init_alpha=0.3, backup_entropy=False))
    c_nb, a_nb, al_nb, td_nb, _ = sac.losses(st_nb, st.actor_params, st.critic_params, st.log_alpha, b, w, key)
    y_nb = np.asarray(b.reward) + 0.95 * (1 - np.asarray(b.terminal)) * nq
    assert np.allclose(c_nb, np.mean((q0 - y_nb) ** 2) + np.mean((q1 - y_nb) ** 2), rtol=1e-4)
    assert np.allclose(td_nb, y_nb - 0.5 * (q0 + q1), atol=1e-4)
    assert np.allclose(a_nb, a_loss) and np.allclose(al_nb, al_loss)


def test_tanh_log_det_is_stable_for_large_preactivations():
    actor = GaussianActor((4,), ACT, -5.0, 2.0)
    params = actor.init(jax.random.PRNGKey(0), jnp.zeros((1, OBS)))
    params = jax.tree.map(lambda x: 100.0 * x, params)
    a, logp = sac.sample_action(actor, params, jnp.ones((2, OBS)), jax.random.PRNGKey(1))
    assert np.isfinite(np.asarray(logp)).all() and (np.abs(np.asarray(a)) <= 1).all()


@pytest.mark.parametrize("module", [ddpg, sac])
def test_target_update_is_the_soft_update(module):
    cfg = AgentConfig(algo=module.__name__.split(".")[-1], hidden=(8,), tau=0.1)
    st = module.init(jax.random.PRNGKey(0), OBS, ACT, cfg, LOW, HIGH)
    new, info = module.update(st, _batch())
    expect = soft_update(st.target_critic_params, new.critic_params, 0.1)
    for a, b in zip(jax.tree.leaves(new.target_critic_params), jax.tree.leaves(expect)):
        assert np.allclose(a, b, atol=1e-7)
    assert np.allclose(jax.tree.leaves(soft_update({"x": jnp.ones(2)}, {"x": jnp.zeros(2)}, 0.25))[0], 0.75)
    assert info["td_error"].shape == (B,)


def test_sac_temperature_moves_toward_target_entropy():
    """With a broad policy (tanh of N(0, 1): entropy about 1.6 > -|A|), alpha must fall; with a narrow one, rise."""
    cfg = AgentConfig(algo="sac", hidden=(8,), alpha_lr=1e-2)
    b = _batch()
    for log_std, direction in ((0.0, -1), (-4.5, +1)):
        st = sac.init(jax.random.PRNGKey(0), OBS, ACT, cfg, LOW, HIGH)
        # Force the actor's log-std head: zero kernel, bias = log_std.
        p = jax.tree.map(lambda x: x, st.actor_params)
        dense = p["params"]["MLP_0"]["Dense_1"]
        dense["kernel"] = jnp.zeros_like(dense["kernel"])
        dense["bias"] = jnp.concatenate([jnp.zeros(ACT), jnp.full(ACT, log_std)])
        st = st.replace(actor_params=p)
        alpha0 = float(jnp.exp(st.log_alpha))
        for _ in range(5):
            st, info = sac.update(st, b)
        assert np.sign(float(info["temperature"]) - alpha0) == direction


def test_sac_temperature_loss_uses_the_configured_target_entropy():
    """-mean(log alpha (log pi + H)) by hand, H = -|A| by default and agent.target_entropy where set; the
    gradient's sign says which way alpha moves (down when the policy's entropy is above H)."""
    logp = jnp.asarray([-1.0, 2.5, 4.0])  # entropy estimate -mean(logp) = -1.833
    for target, expect_h in ((None, -3.0), (-6.0, -6.0), (-1.0, -1.0)):
        st = sac.init(
            jax.random.PRNGKey(0), OBS, ACT, AgentConfig(algo="sac", hidden=(8,), target_entropy=target), LOW, HIGH
        )
        la = jnp.asarray(np.log(0.7), jnp.float32)
        want = -np.mean(np.log(0.7) * (np.asarray(logp) + expect_h))
        np.testing.assert_allclose(float(sac.temperature_loss(st, la, logp)), want, rtol=1e-6)
        grad = float(jax.grad(lambda x: sac.temperature_loss(st, x, logp))(la))
        # entropy -1.833 above H = -3 or -6: alpha falls (positive gradient); below H = -1: alpha rises.
        assert np.sign(grad) == (1.0 if expect_h < -1.833 else -1.0)


def test_sac_target_entropy_is_validated():
    with pytest.raises(ConfigError, match="agent.target_entropy"):
        AgentConfig(algo="sac", target_entropy=float("nan"))
    # Above |A| log 2 (2.079 for 3 dimensions) no policy on [-1, 1]^3 reaches it: refused when |A| is known.
    with pytest.raises(ConfigError, match=r"agent.target_entropy=2.5 .*at most .*2.0794"):
        sac.init(jax.random.PRNGKey(0), OBS, ACT, AgentConfig(algo="sac", hidden=(8,), target_entropy=2.5), LOW, HIGH)
    sac.init(jax.random.PRNGKey(0), OBS, ACT, AgentConfig(algo="sac", hidden=(8,), target_entropy=2.0), LOW, HIGH)


@pytest.mark.parametrize("algo", ["ddpg", "sac"])
def test_act_stays_in_the_action_box_and_greedy_is_deterministic(algo):
    agent = agents.get(algo)
    st = agent.init(jax.random.PRNGKey(0), OBS, ACT, AgentConfig(algo=algo, hidden=(8,)), LOW, HIGH)
    obs = jnp.asarray(np.random.default_rng(0).normal(size=(50, OBS)) * 10, jnp.float32)
    a = agent.act(st, obs, jax.random.PRNGKey(1), True)
    assert a.shape == (50, ACT) and (np.abs(np.asarray(a)) <= 0.1 + 1e-7).all()
    g1 = agent.act(st, obs, jax.random.PRNGKey(1), False)
    g2 = agent.act(st, obs, jax.random.PRNGKey(2), False)
    assert np.array_equal(g1, g2)


def test_bad_agent_config():
    with pytest.raises(ConfigError, match="agent.gamma"):
        AgentConfig(gamma=1.5)
    with pytest.raises(ConfigError, match="algo='td3'"):
        agents.get("td3")
    with pytest.raises(ConfigError, match="agent.hidden"):
        AgentConfig(hidden=())
    with pytest.raises(ConfigError, match="agent.backup_entropy='no' must be true or false"):
        AgentConfig(backup_entropy="no")
