"""Each reward term against a hand computation (DESIGN.md, Rewards)."""

import numpy as np
import pytest

from netm_jax import rewards
from netm_jax.rewards import RewardConfig
from netm_jax.validation import ConfigError

OSR = RewardConfig(name="osr")
GSR = RewardConfig(name="gsr")


def test_osr_outside_phi_is_attraction_only():
    r, t = rewards.reward(OSR, 0.2, 0.3, 0.5, np.zeros(3), np.zeros(3))
    assert np.isclose(t["attraction"], -250 * 0.04)
    assert t["repulsion"] == 0.0
    assert np.isclose(r, -10.0)


def test_osr_inside_phi():
    # dT = 0.1, dO = 0.05 < phi = 0.1: Ro = 15 * (0.1 / 0.05 - 1) = 15.
    r, t = rewards.reward(OSR, 0.1, 0.1, 0.05, np.zeros(3), np.zeros(3))
    assert np.isclose(t["repulsion"], -15.0)
    assert np.isclose(r, -2.5 - 15.0)


def test_osr_floor_keeps_contact_finite():
    # dO = -0.2 (penetration) is floored at 0.01: Ro = 15 * (0.1 / 0.01 - 1) = 135.
    r, t = rewards.reward(OSR, 0.0, 0.0, -0.2, np.zeros(3), np.zeros(3))
    assert np.isclose(t["repulsion"], -135.0)
    assert np.isfinite(r)


def test_osr_ignores_gsr_terms():
    _, t = rewards.reward(OSR, 0.01, 0.5, 0.5, np.ones(3), np.zeros(3))
    assert t["velocity"] == t["progress"] == t["arrival"] == 0.0


def test_gsr_terms_by_hand():
    ve, vt = np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.2, 0.0])
    # dT = 0.04 <= eps, shrank from 0.06; dO = 0.1.
    r, t = rewards.reward(GSR, 0.04, 0.06, 0.1, ve, vt)
    assert np.isclose(t["attraction"], -250 * 0.0016)
    assert np.isclose(t["velocity"], -10 * (0.01 + 0.04))
    assert np.isclose(t["repulsion"], -15 * (1 / 1.1) ** 35, rtol=1e-5)
    assert np.isclose(t["progress"], 0.2)
    assert np.isclose(t["arrival"], 4.0)
    assert np.isclose(r, -0.4 - 0.5 - 15 * (1 / 1.1) ** 35 + 0.2 + 4.0, rtol=1e-5)


def test_gsr_progress_sign_and_tie():
    z = np.zeros(3)
    assert np.isclose(rewards.reward(GSR, 0.3, 0.2, 1.0, z, z)[1]["progress"], -0.2)  # grew
    assert rewards.reward(GSR, 0.3, 0.3, 1.0, z, z)[1]["progress"] == 0.0  # equal
    assert rewards.reward(GSR, 0.3, 0.3, 1.0, z, z)[1]["arrival"] == 0.0  # far


def test_gsr_repulsion_at_contact_is_c2():
    z = np.zeros(3)
    assert np.isclose(rewards.reward(GSR, 1.0, 1.0, -0.05, z, z)[1]["repulsion"], -15.0)


def test_defaults_are_table1():
    c = RewardConfig()
    assert (c.c1, c.c2, c.n, c.tau, c.delta, c.eps) == (250.0, 15.0, 35.0, 0.2, 4.0, 0.05)


@pytest.mark.parametrize(
    "kw, field",
    [({"eps": 0.0}, "reward.eps"), ({"c1": -1.0}, "reward.c1"), ({"name": "gsrr"}, "reward"), ({"phi": -1.0}, "reward.phi")],
)
def test_bad_constants_name_the_field(kw, field):
    with pytest.raises(ConfigError, match=field):
        RewardConfig(**kw)
