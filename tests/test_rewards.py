"""Each reward term against a hand computation (docs/paper.md, Rewards)."""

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


def test_gsr_repulsion_as_written_grows_inside_a_cube():
    # The signed distance as the formula has it: 5 cm deep, -15 (1 / 0.95)^35 = -90.32; at contact exactly -c2.
    z = np.zeros(3)
    assert np.isclose(rewards.reward(GSR, 1.0, 1.0, -0.05, z, z)[1]["repulsion"], -15 * (1 / 0.95) ** 35, rtol=1e-5)
    assert np.isclose(rewards.reward(GSR, 1.0, 1.0, -0.05, z, z)[1]["repulsion"], -90.32, atol=0.01)
    assert np.isclose(rewards.reward(GSR, 1.0, 1.0, 0.0, z, z)[1]["repulsion"], -15.0)


def test_gsr_clipped_distance_caps_contact_at_c2():
    z = np.zeros(3)
    cfg = RewardConfig(name="gsr", gsr_distance="clipped")
    assert np.isclose(rewards.reward(cfg, 1.0, 1.0, -0.05, z, z)[1]["repulsion"], -15.0)
    # Outside a cube both readings agree: 2 cm away, -15 (1 / 1.02)^35 = -7.50.
    for c in (GSR, cfg):
        assert np.isclose(rewards.reward(c, 1.0, 1.0, 0.02, z, z)[1]["repulsion"], -7.500, atol=1e-3)


@pytest.mark.parametrize("kw", [{"name": "gsr", "gsr_distance": "clip"}, {"name": "osr", "gsr_distance": "clipped"}])
def test_bad_gsr_distance_names_the_field(kw):
    with pytest.raises(ConfigError, match="reward.gsr_distance"):
        RewardConfig(**kw)


def test_defaults_are_table1():
    c = RewardConfig()
    assert (c.c1, c.c2, c.n, c.tau, c.delta, c.eps) == (250.0, 15.0, 35.0, 0.2, 4.0, 0.05)


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"eps": 0.0}, "reward.eps"),
        ({"c1": -1.0}, "reward.c1"),
        ({"name": "gsrr"}, "reward"),
        ({"phi": -1.0}, "reward.phi"),
    ],
)
def test_bad_constants_name_the_field(kw, field):
    with pytest.raises(ConfigError, match=field):
        RewardConfig(**kw)


def test_gsr_local_repulsion_by_hand():
    # c2_local = 15 adds OSR's local term: at dO = 0.05 < phi, 15 * (0.1 / 0.05 - 1) = 15 on top of the global term.
    z = np.zeros(3)
    cfg = RewardConfig(name="gsr", c2_local=15.0)
    _, t = rewards.reward(cfg, 1.0, 1.0, 0.05, z, z)
    assert np.isclose(t["repulsion"], -15 * (1 / 1.05) ** 35 - 15.0, rtol=1e-5)
    # Outside phi only the global term is left; at penetration the floor caps the local one at 135.
    assert np.isclose(rewards.reward(cfg, 1.0, 1.0, 0.3, z, z)[1]["repulsion"], -15 * (1 / 1.3) ** 35, rtol=1e-5)
    deep = rewards.reward(cfg, 1.0, 1.0, -0.2, z, z)[1]["repulsion"]
    assert np.isclose(deep, -15 * (1 / 0.8) ** 35 - 135.0, rtol=1e-5)


def test_gsr_reduced_to_osr_plus_arrival():
    # GSR without its own repulsion, velocity and progress terms, with c2_local = OSR's c2: OSR + R2, term for term.
    cfg = RewardConfig(name="gsr", c2=0.0, c3=0.0, tau=0.0, c2_local=15.0)
    rng = np.random.default_rng(0)
    for _ in range(20):
        d_t, d_prev, d_o = rng.uniform(0, 0.2), rng.uniform(0, 0.2), rng.uniform(-0.05, 0.3)
        ve, vt = rng.normal(size=3), rng.normal(size=3)
        r, t = rewards.reward(cfg, d_t, d_prev, d_o, ve, vt)
        r_osr, t_osr = rewards.reward(OSR, d_t, d_prev, d_o, ve, vt)
        assert np.isclose(t["repulsion"], t_osr["repulsion"], rtol=1e-6)
        assert np.isclose(r, r_osr + (4.0 if d_t <= 0.05 else 0.0), rtol=1e-6)


def test_local_repulsion_traced_weight_matches_the_constant():
    import jax

    z = np.zeros(3)
    swept = jax.jit(lambda w: rewards.reward(rewards.with_values(GSR, {"c2_local": w}), 0.1, 0.1, 0.04, z, z)[0])
    fixed = rewards.reward(RewardConfig(name="gsr", c2_local=7.5), 0.1, 0.1, 0.04, z, z)[0]
    assert np.isclose(swept(7.5), fixed, rtol=1e-6)
    assert np.isclose(swept(0.0), rewards.reward(GSR, 0.1, 0.1, 0.04, z, z)[0], rtol=1e-6)


@pytest.mark.parametrize("kw", [{"name": "osr", "c2_local": 15.0}, {"name": "gsr", "c2_local": -1.0}])
def test_bad_local_repulsion_names_the_field(kw):
    with pytest.raises(ConfigError, match="reward.c2_local"):
        RewardConfig(**kw)


def test_swept_phi_matches_the_constant_and_is_checked_against_the_floor():
    import jax

    z = np.zeros(3)
    swept = jax.jit(lambda phi: rewards.reward(rewards.with_values(OSR, {"phi": phi}), 0.1, 0.1, 0.04, z, z)[0])
    assert np.isclose(
        swept(0.05), rewards.reward(RewardConfig(name="osr", phi=0.05), 0.1, 0.1, 0.04, z, z)[0], rtol=1e-6
    )
    assert np.isclose(swept(0.03), -2.5)  # dO = 0.04 is outside a 0.03 m range: attraction only
    with pytest.raises(ConfigError, match=r"reward_sweep\[1\]: reward.phi=0.005 is below reward.distance_floor=0.01"):
        rewards.check_values(OSR, {"phi": 0.005}, "reward_sweep[1]")


def test_command_line_constants_parse_check_and_read_back():
    from netm_jax import config_io

    assert rewards.parse_constant("phi=0.05") == ("phi", 0.05)
    for bad in ("phi", "=1", "phi=x"):
        with pytest.raises(ValueError, match="is not KEY=NUMBER"):
            rewards.parse_constant(bad)
    cfg = rewards.replace_constants(OSR, {"phi": 0.05, "delta": 8.0}, "--reward-set")
    assert (cfg.phi, cfg.delta, cfg.name) == (0.05, 8.0, "osr")
    with pytest.raises(ConfigError, match="--reward-set: unknown reward constant.*phii.*allowed: c1"):
        rewards.replace_constants(OSR, {"phii": 1.0}, "--reward-set")
    with pytest.raises(ConfigError, match="--reward-set: reward.c2_local"):
        rewards.replace_constants(OSR, {"c2_local": 1.0}, "--reward-set")
    assert rewards.changed_constants(config_io.to_dict(cfg)) == {"phi": 0.05, "delta": 8.0}
    assert rewards.changed_constants(config_io.to_dict(GSR)) == {}
