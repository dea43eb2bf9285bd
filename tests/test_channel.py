"""Channel: eq. (1)-(2) and the sum rate against a scalar reference, precision, the registry."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from uavqirl.model.scenarios.scenario import Scenario, ScenarioError
from uavqirl.model.world import channel
from uavqirl.model.world.channel import (
    CHANNEL_MODELS,
    register_channel_model,
    unregister_channel_model,
    user_rates_bps,
)


def scenario(users: list[dict[str, Any]] | None = None, **changes: Any) -> Scenario:
    """A paper-geometry scenario with given users and top-level table changes."""
    data = Scenario.load("paper-env1").to_dict()
    if users is not None:
        data["users"] = users
    for dotted, value in changes.items():
        table, key = dotted.split("__")
        data[table][key] = value
    return Scenario.from_dict(data, source="test")


def user(x: float, y: float, power_w: float = 1.0, noise_w: float = 1.0,
         bandwidth_hz: float = 2e6) -> dict[str, Any]:
    return {"position_m": [x, y], "power_w": power_w, "noise_w": noise_w,
            "bandwidth_hz": bandwidth_hz}


def reference_rate(s: Scenario, ix: int, iy: int, k: int) -> float:
    """User k's rate (bit/s) with the UAV over cell (ix, iy), one scalar at a time."""
    u = s.users[k]
    width = (s.x_m[1] - s.x_m[0]) / s.cells[0]
    height = (s.y_m[1] - s.y_m[0]) / s.cells[1]
    x = s.x_m[0] + (ix + 0.5) * width
    y = s.y_m[0] + (iy + 0.5) * height
    d = math.sqrt((x - u.position_m[0]) ** 2 + (y - u.position_m[1]) ** 2 + s.altitude_m ** 2)
    pl_db = 20 * math.log10(d) + 20 * math.log10(s.carrier_hz) - 147.55  # eq. (1)
    gamma = u.power_w / (u.noise_w * 10 ** (pl_db / 10))  # eq. (2)
    return u.bandwidth_hz * math.log1p(gamma) / math.log(2)


@pytest.fixture
def constant_model() -> Iterator[str]:
    """A registered model with a constant 80 dB path loss (Gamma = P / sigma^2 * 1e-8)."""
    name = "test-constant-80db"

    @register_channel_model(name)
    def constant(uav_xyz: Any, users_xyz: Any, carrier_hz: float) -> Any:
        return np.full((uav_xyz.shape[0], users_xyz.shape[0]), 80.0)

    yield name
    unregister_channel_model(name)


# ---------------------------------------------------------------------------------------------
# Eq. (1)-(2) and the sum rate
# ---------------------------------------------------------------------------------------------
UNEVEN_USERS = [user(30, 50), user(170, 20, power_w=0.5, noise_w=2.0, bandwidth_hz=1e6),
                user(-40, 260, power_w=3.0, bandwidth_hz=3.5e6), user(101, 99, noise_w=1e-3)]


@pytest.mark.parametrize(
    "make",
    [
        lambda: Scenario.load("paper-env1"),
        lambda: Scenario.load("paper-env2"),
        lambda: scenario(UNEVEN_USERS),
        lambda: scenario(UNEVEN_USERS, channel__carrier_hz=5.8e9, uav__altitude_m=35.5),
    ],
    ids=["paper-env1", "paper-env2", "uneven-users", "other-carrier-and-altitude"],
)
def test_reward_field_equals_a_scalar_reference(make: Any) -> None:
    s = make()
    n1, n2 = s.cells
    expected = np.array([[sum(reference_rate(s, ix, iy, k) for k in range(len(s.users)))
                          for iy in range(n2)] for ix in range(n1)])
    per_user = np.array([[[reference_rate(s, ix, iy, k) for k in range(len(s.users))]
                          for iy in range(n2)] for ix in range(n1)])
    np.testing.assert_allclose(s.reward_field(), expected, rtol=1e-12, atol=0)
    np.testing.assert_allclose(s.user_rate_field(), per_user, rtol=1e-12, atol=0)


def test_reward_field_on_a_non_square_grid_is_indexed_ix_iy(tmp_path: Any) -> None:
    # 10 x 5 cells of 20 m; one user over cell (8, 1): the field peaks there, not at (1, 8).
    s = scenario([user(170, 30)], area__y_m=[0, 100], area__cells=[10, 5],
                 uav__start_m=[10, 90], uav__destination_m=[190, 10])
    field = s.reward_field()
    assert field.shape == (10, 5)
    assert np.unravel_index(np.argmax(field), field.shape) == s.cell_of((170, 30)) == (8, 1)
    assert field[8, 1] == pytest.approx(reference_rate(s, 8, 1, 0), rel=1e-12)
    assert field[0, 4] == pytest.approx(reference_rate(s, 0, 4, 0), rel=1e-12)


def test_paper_numbers_give_a_snr_about_1e_8() -> None:
    # Straight below the UAV: d = H = 100 m, PL = 40 + 186.02 - 147.55 = 78.47 dB.
    s = scenario([user(110, 110)])
    pl_db = 20 * math.log10(100) + 20 * math.log10(2e9) - 147.55
    gamma = 10 ** (-pl_db / 10)
    assert 1e-8 < gamma < 2e-8
    assert s.reward_field()[5, 5] == pytest.approx(2e6 * math.log1p(gamma) / math.log(2),
                                                   rel=1e-13)


def test_rate_is_in_bits_per_second_log2() -> None:
    # A 0 dB path loss with P = sigma^2 gives Gamma = 1: w log2(2) = w exactly.
    name = "test-zero-db"
    register_channel_model(name)(lambda u, g, f: np.zeros((len(u), len(g))))
    try:
        xyz = np.zeros((3, 3))
        rates = user_rates_bps(xyz, xyz[:2], np.ones(2), np.ones(2), np.array([2e6, 1e6]),
                               2e9, name)
        np.testing.assert_array_equal(rates, np.tile([2e6, 1e6], (3, 1)))
    finally:
        unregister_channel_model(name)


# ---------------------------------------------------------------------------------------------
# Precision: log1p
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("power_w", "rtol"), [(1.0, 1e-7), (1e-5, 1e-12)])
def test_log1p_keeps_precision_at_tiny_snr(constant_model: str, power_w: float,
                                           rtol: float) -> None:
    # Gamma = P * 1e-8: the rate is w (Gamma - Gamma^2 / 2 + ...) / ln 2. At Gamma = 1e-8 the
    # first term alone is within 1e-7; at Gamma = 1e-13 the two-term series is exact to 1e-12,
    # which log2(1 + Gamma) (1 + Gamma rounded first) misses by about 1e-4.
    s = scenario([user(30, 50, power_w=power_w)], channel__model=constant_model)
    gamma = power_w * 1e-8
    w = 2e6
    field = s.reward_field()
    assert np.all(field == field[0, 0])
    first_term = w * gamma / math.log(2)
    two_terms = w * (gamma - gamma**2 / 2) / math.log(2)
    assert field[0, 0] == pytest.approx(first_term, rel=1e-7)
    assert field[0, 0] == pytest.approx(two_terms, rel=rtol)
    naive = w * math.log2(1 + gamma)
    if power_w < 1e-3:
        assert abs(naive / two_terms - 1) > 1e-6  # the test can tell log1p from log2(1 + x)


# ---------------------------------------------------------------------------------------------
# Structure: symmetry, per-user fields, scaling
# ---------------------------------------------------------------------------------------------
def test_a_user_at_the_centre_gives_a_symmetric_field() -> None:
    s = scenario([user(100, 100)])
    field = s.reward_field()
    np.testing.assert_array_equal(field, field[::-1, :])
    np.testing.assert_array_equal(field, field[:, ::-1])
    np.testing.assert_array_equal(field, field.T)
    assert field[4, 4] == field.max()
    assert field[0, 0] == field.min()
    assert field[4, 4] > field[3, 4] > field[2, 4] > field[1, 4] > field[0, 4]


def test_four_mirrored_users_give_a_symmetric_field() -> None:
    s = scenario([user(30, 50), user(170, 50), user(30, 150), user(170, 150)])
    field = s.reward_field()
    np.testing.assert_allclose(field, field[::-1, :], rtol=1e-14)
    np.testing.assert_allclose(field, field[:, ::-1], rtol=1e-14)


def test_per_user_fields_sum_to_the_reward_field() -> None:
    s = scenario(UNEVEN_USERS)
    per_user = s.user_rate_field()
    assert per_user.shape == (10, 10, len(UNEVEN_USERS))
    np.testing.assert_allclose(per_user.sum(axis=-1), s.reward_field(), rtol=1e-15)
    for k, u in enumerate(UNEVEN_USERS):  # each user's slice is that user alone
        alone = scenario([u])
        np.testing.assert_allclose(per_user[:, :, k], alone.reward_field(), rtol=1e-15)


def test_scaling_every_bandwidth_by_2_10_scales_the_field_exactly() -> None:
    s = Scenario.load("paper-env2")
    data = s.to_dict()
    data["channel"]["bandwidth_hz"] *= 1024
    for u in data["users"]:
        u["bandwidth_hz"] *= 1024
    scaled = Scenario.from_dict(data)
    np.testing.assert_array_equal(scaled.reward_field(), s.reward_field() * 1024)  # bitwise
    np.testing.assert_array_equal(scaled.user_rate_field(), s.user_rate_field() * 1024)


def test_rate_falls_with_distance_and_rises_with_power() -> None:
    xyz_uav = np.array([[0.0, 0.0, 100.0], [50.0, 0.0, 100.0], [200.0, 0.0, 100.0]])
    one_user = np.zeros((1, 3))
    rates = user_rates_bps(xyz_uav, one_user, np.ones(1), np.ones(1), np.full(1, 2e6), 2e9)
    assert rates.shape == (3, 1)
    assert rates[0, 0] > rates[1, 0] > rates[2, 0] > 0
    louder = user_rates_bps(xyz_uav, one_user, np.full(1, 2.0), np.ones(1), np.full(1, 2e6), 2e9)
    assert np.all(louder > rates)


def test_free_space_loss_is_eq_1() -> None:
    d = np.array([[0.0, 0.0, 100.0]])
    users = np.array([[0.0, 0.0, 0.0], [300.0, 400.0, 100.0]])  # distances 100 m and 500 m
    loss = channel.free_space_path_loss_db(d, users, 2e9)
    expected = [20 * math.log10(dist) + 20 * math.log10(2e9) - 147.55 for dist in (100, 500)]
    np.testing.assert_allclose(loss, [expected], rtol=1e-14)


# ---------------------------------------------------------------------------------------------
# The registry
# ---------------------------------------------------------------------------------------------
def test_free_space_is_registered_first() -> None:
    assert next(iter(CHANNEL_MODELS)) == "free-space"
    assert CHANNEL_MODELS["free-space"] is channel.free_space_path_loss_db


def test_a_registered_model_is_used_by_a_scenario(constant_model: str) -> None:
    assert constant_model in CHANNEL_MODELS
    s = scenario(None, channel__model=constant_model)
    expected = 5 * 2e6 * math.log1p(1e-8) / math.log(2)  # 5 users, Gamma = 1e-8 each
    np.testing.assert_allclose(s.reward_field(), np.full((10, 10), expected), rtol=1e-15)
    assert not np.allclose(s.reward_field(), Scenario.load("paper-env1").reward_field())
    toml = s.to_toml()
    assert f'model = "{constant_model}"' in toml
    assert Scenario.from_toml(toml) == s


def test_a_model_is_gone_after_unregistering(constant_model: str) -> None:
    unregister_channel_model(constant_model)
    try:
        assert constant_model not in CHANNEL_MODELS
        with pytest.raises(ValueError, match="unknown channel model"):
            user_rates_bps(np.zeros((1, 3)), np.ones((1, 3)), np.ones(1), np.ones(1),
                           np.ones(1), 2e9, constant_model)
        with pytest.raises(KeyError, match="no channel model"):
            unregister_channel_model(constant_model)
    finally:  # the fixture unregisters it again
        register_channel_model(constant_model)(lambda u, g, f: np.full((len(u), len(g)), 80.))


def test_duplicate_registration_errors(constant_model: str) -> None:
    with pytest.raises(ValueError, match="'free-space' is already registered"):
        register_channel_model("free-space")
    with pytest.raises(ValueError, match=f"'{constant_model}' is already registered"):
        register_channel_model(constant_model)(lambda u, g, f: np.zeros((len(u), len(g))))
    assert CHANNEL_MODELS["free-space"] is channel.free_space_path_loss_db


@pytest.mark.parametrize("name", ["", None, 3])
def test_a_model_name_must_be_a_non_empty_string(name: Any) -> None:
    with pytest.raises(ValueError, match="non-empty string"):
        register_channel_model(name)


@pytest.mark.parametrize(
    ("returned", "message"),
    [
        (lambda m, k: np.zeros((k, m)), r"returned shape \(5, 100\), expected \(100, 5\)"),
        (lambda m, k: np.full((m, k), np.nan), "non-finite path loss"),
    ],
)
def test_a_model_returning_bad_values_is_reported(returned: Any, message: str) -> None:
    name = "test-bad-model"
    register_channel_model(name)(lambda u, g, f: returned(len(u), len(g)))
    try:
        # The loader computes the rate field, so the scenario itself is refused, by key.
        with pytest.raises(ScenarioError, match=message) as info:
            scenario(None, channel__model=name)
        assert info.value.key in ("channel.model", "users[0]")
    finally:
        unregister_channel_model(name)
