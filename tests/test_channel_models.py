"""The Al-Hourani and 3GPP UMa-AV models, the LoS modes and thermal noise, each against values
computed here from the formulas (one scalar at a time), hand values and published ones."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w

from tests.cli_errors import assert_one_error_line
from uavqirl.cli import app as cli
from uavqirl.model.scenarios.scenario import Scenario, ScenarioError
from uavqirl.model.world import channel

ENVIRONMENTS = {  # (a, b, eta_LoS dB, eta_NLoS dB), as Al-Hourani et al. tabulate them
    "suburban": (4.88, 0.43, 0.1, 21.0),
    "urban": (9.61, 0.16, 1.0, 20.0),
    "dense-urban": (12.08, 0.11, 1.6, 23.0),
    "highrise": (27.23, 0.08, 2.3, 34.0),
}
USERS = [
    {"position_m": [30.0, 50.0], "power_w": 0.1, "noise_psd_dbm_hz": -174.0,
     "noise_figure_db": 9.0, "bandwidth_hz": 2e6},
    {"position_m": [170.0, 20.0], "power_w": 0.2, "noise_w": 1e-12, "bandwidth_hz": 1e6},
    {"position_m": [-400.0, 900.0], "power_w": 1.0, "noise_psd_dbm_hz": -170.0,
     "bandwidth_hz": 3e6},
    {"position_m": [105.0, 95.0], "power_w": 0.1, "noise_w": 1e-13, "bandwidth_hz": 2e6},
]


def data(channel_: dict[str, Any] | None = None, users: list[dict[str, Any]] | None = None,
         **uav: Any) -> dict[str, Any]:
    """paper-env1 with the given [channel] keys added, other users and [uav] changes."""
    d = Scenario.load("paper-env1").to_dict()
    d["channel"].update(channel_ or {})
    d["uav"].update(uav)
    if users is not None:
        d["users"] = users
    return d


def load(channel_: dict[str, Any] | None = None, users: list[dict[str, Any]] | None = None,
         **uav: Any) -> Scenario:
    return Scenario.from_dict(data(channel_, users, **uav), source="test")


# ---------------------------------------------------------------------------------------------
# The formulas, written out here one link at a time
# ---------------------------------------------------------------------------------------------
def noise_w(u: dict[str, Any]) -> float:
    if "noise_w" in u:
        return float(u["noise_w"])
    return 10 ** ((u["noise_psd_dbm_hz"] + u.get("noise_figure_db", 0.0) - 30) / 10) \
        * u["bandwidth_hz"]


def link(s: Scenario, ix: int, iy: int, k: int) -> tuple[float, float, float]:
    """(d2D, d3D, H) between cell (ix, iy)'s centre and user k."""
    u = s.users[k]
    x = s.x_m[0] + (ix + 0.5) * (s.x_m[1] - s.x_m[0]) / s.cells[0]
    y = s.y_m[0] + (iy + 0.5) * (s.y_m[1] - s.y_m[0]) / s.cells[1]
    d2 = math.hypot(x - u.position_m[0], y - u.position_m[1])
    return d2, math.sqrt(d2 * d2 + s.altitude_m ** 2), s.altitude_m


def al_hourani(d2: float, d3: float, h: float, f: float, a: float, b: float, eta_l: float,
               eta_n: float) -> tuple[float, float, float]:
    """(PL_LoS, PL_NLoS, P_LoS) of the Al-Hourani model."""
    fspl = 20 * math.log10(d3) + 20 * math.log10(f) - 147.55
    theta = math.degrees(math.atan2(h, d2))
    return fspl + eta_l, fspl + eta_n, 1 / (1 + a * math.exp(-b * (theta - a)))


def uma_av(d2: float, d3: float, h: float, f: float) -> tuple[float, float, float]:
    """(PL_LoS, PL_NLoS, P_LoS) of 3GPP TR 36.777 UMa-AV."""
    fg = f / 1e9
    los = 28.0 + 22 * math.log10(d3) + 20 * math.log10(fg)
    nlos = (-17.5 + (46 - 7 * math.log10(h)) * math.log10(d3)
            + 20 * math.log10(40 * math.pi * fg / 3))
    if h > 100:
        p = 1.0
    else:
        d1 = max(460 * math.log10(h) - 700, 18.0)
        p1 = 4300 * math.log10(h) - 3800
        p = 1.0 if d2 <= d1 else d1 / d2 + math.exp(-d2 / p1) * (1 - d1 / d2)
    return los, nlos, p


def reference_rate(s: Scenario, raw: list[dict[str, Any]], ix: int, iy: int, k: int,
                   mode: str, params: tuple[float, ...] | None) -> float:
    d2, d3, h = link(s, ix, iy, k)
    if params is None:
        los, nlos, p = uma_av(d2, d3, h, s.carrier_hz)
    else:
        los, nlos, p = al_hourani(d2, d3, h, s.carrier_hz, *params)
    u = raw[k]

    def rate(pl: float) -> float:
        return u["bandwidth_hz"] * math.log1p(u["power_w"] / (noise_w(u) * 10 ** (pl / 10))) \
            / math.log(2)

    if mode == "los":
        return rate(los)
    if mode == "expected-path-loss":
        return rate(p * los + (1 - p) * nlos)
    return p * rate(los) + (1 - p) * rate(nlos)


MODES = ["los", "expected-path-loss", "expected-rate"]


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("environment", list(ENVIRONMENTS))
def test_al_hourani_rate_field_equals_the_formulas(environment: str, mode: str) -> None:
    s = load({"model": "al-hourani", "environment": environment, "los": mode}, USERS)
    rates = s.user_rate_field()
    for ix in range(s.cells[0]):
        for iy in range(s.cells[1]):
            for k in range(len(USERS)):
                expected = reference_rate(s, USERS, ix, iy, k, mode, ENVIRONMENTS[environment])
                assert rates[ix, iy, k] == pytest.approx(expected, rel=1e-11)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("altitude_m", [30.0, 60.0, 100.0, 150.0, 300.0])
def test_uma_av_rate_field_equals_the_formulas(altitude_m: float, mode: str) -> None:
    s = load({"model": "3gpp-uma-av", "los": mode}, USERS, altitude_m=altitude_m)
    rates = s.user_rate_field()
    for ix in range(s.cells[0]):
        for iy in range(s.cells[1]):
            for k in range(len(USERS)):
                expected = reference_rate(s, USERS, ix, iy, k, mode, None)
                assert rates[ix, iy, k] == pytest.approx(expected, rel=1e-11)


def test_the_default_los_mode_is_expected_path_loss_and_naming_it_changes_nothing() -> None:
    omitted = load({"model": "al-hourani", "environment": "urban"}, USERS)
    named = load({"model": "al-hourani", "environment": "urban", "los": "expected-path-loss"},
                 USERS)
    assert omitted.los_mode == named.los_mode == "expected-path-loss"
    assert omitted == named
    assert omitted.to_dict() == named.to_dict()
    assert np.array_equal(omitted.reward_field(), named.reward_field())
    other = load({"model": "al-hourani", "environment": "urban", "los": "expected-rate"}, USERS)
    assert other != omitted
    assert other.to_dict()["channel"]["los"] == "expected-rate"


def test_the_modes_order_as_jensen_and_the_los_bound_say() -> None:
    # rate(PL) is convex in PL (dB): the average of the rates is above the rate of the average,
    # and both lie between the NLoS-only and LoS-only rates.
    fields = {m: load({"model": "al-hourani", "environment": "urban", "los": m}, USERS)
              .user_rate_field() for m in MODES}
    assert np.all(fields["expected-rate"] >= fields["expected-path-loss"] * (1 - 1e-12))
    assert np.all(fields["los"] >= fields["expected-rate"] * (1 - 1e-12))
    assert np.any(fields["los"] > fields["expected-rate"] * 1.01)


def test_overrides_replace_single_parameters() -> None:
    over = {"a": 5.0, "b": 0.3, "eta_los_db": 0.5, "eta_nlos_db": 25.0}
    for name, value in over.items():
        s = load({"model": "al-hourani", "environment": "highrise", name: value}, USERS)
        expected = dict(zip(("a", "b", "eta_los_db", "eta_nlos_db"),
                            ENVIRONMENTS["highrise"], strict=True)) | {name: value}
        assert s.channel_parameters == expected
        again = Scenario.from_toml(s.to_toml())
        assert again == s
        assert np.array_equal(again.reward_field(), s.reward_field())
        params = tuple(expected.values())
        assert s.user_rate_field()[2, 3, 0] == pytest.approx(
            reference_rate(s, USERS, 2, 3, 0, "expected-path-loss", params), rel=1e-11)


# ---------------------------------------------------------------------------------------------
# Published and hand values
# ---------------------------------------------------------------------------------------------
def _p_los(model: str, h: float, d2: float, params: dict[str, float]) -> float:
    uav = np.array([[d2, 0.0, h]])
    users = np.zeros((1, 3))
    return float(channel.LOS_CHANNEL_MODELS[model].p_los(uav, users, 2e9, params)[0, 0])


@pytest.mark.parametrize(("theta", "published"), [(30.0, 0.73), (45.0, 0.97)])
def test_al_hourani_urban_p_los_matches_the_published_values(theta: float,
                                                             published: float) -> None:
    # The S-curve gives 0.7310 at 30 degrees and 0.9677 at 45 (a = 9.61, b = 0.16).
    h = 100.0
    p = _p_los("al-hourani", h, h / math.tan(math.radians(theta)),
               channel.AL_HOURANI_ENVIRONMENTS["urban"])
    assert p == pytest.approx(published, abs=0.005)
    assert p == pytest.approx(1 / (1 + 9.61 * math.exp(-0.16 * (theta - 9.61))), rel=1e-12)
    assert round(p, 4) == {30.0: 0.7310, 45.0: 0.9677}[theta]


def test_al_hourani_p_los_is_one_half_where_the_exponent_says() -> None:
    # 1 / (1 + a e^(-b (theta - a))) = 1/2 at theta = a + ln(a) / b.
    a, b = 9.61, 0.16
    theta = a + math.log(a) / b
    h = 100.0
    p = _p_los("al-hourani", h, h / math.tan(math.radians(theta)),
               {"a": a, "b": b, "eta_los_db": 1.0, "eta_nlos_db": 20.0})
    assert p == pytest.approx(0.5, rel=1e-12)


@pytest.mark.parametrize(
    ("h", "d2", "expected"),
    [
        (50.0, 81.0, 1.0),  # d1 = 460 lg 50 - 700 = 81.50 m: within it
        (50.0, 200.0, 81.5 / 200 + math.exp(-200 / 3505.6) * (1 - 81.5 / 200)),  # beyond
        (30.0, 17.9, 1.0),  # 460 lg 30 - 700 < 18: d1 = 18 m
        (30.0, 40.0, 18 / 40 + math.exp(-40 / (4300 * math.log10(30) - 3800)) * (1 - 18 / 40)),
        (100.0, 5000.0, 220 / 5000 + math.exp(-5000 / 4800) * (1 - 220 / 5000)),  # H = 100
        (100.1, 5000.0, 1.0),  # H > 100 m: always LoS
        (300.0, 1e5, 1.0),
    ],
)
def test_uma_av_p_los_branches(h: float, d2: float, expected: float) -> None:
    assert _p_los("3gpp-uma-av", h, d2, {}) == pytest.approx(expected, rel=2e-4)
    assert _p_los("3gpp-uma-av", h, d2, {}) == pytest.approx(
        uma_av(d2, math.hypot(d2, h), h, 2e9)[2], rel=1e-13)


def test_uma_av_path_losses_by_hand() -> None:
    # H = 100 m straight above the user at 2 GHz: d3D = 100 m, lg d3D = 2, 20 lg 2 = 6.0206.
    uav, users = np.array([[0.0, 0.0, 100.0]]), np.zeros((1, 3))
    model = channel.LOS_CHANNEL_MODELS["3gpp-uma-av"]
    assert model.los_db(uav, users, 2e9, {})[0, 0] == pytest.approx(78.0206, abs=1e-4)
    # -17.5 + (46 - 14) 2 + 20 lg(80 pi / 3) = 46.5 + 38.4624
    assert model.nlos_db(uav, users, 2e9, {})[0, 0] == pytest.approx(84.9624, abs=1e-4)


def test_al_hourani_losses_are_free_space_plus_eta() -> None:
    uav, users = np.array([[30.0, 40.0, 120.0]]), np.zeros((1, 3))
    d3 = 130.0
    fspl = 20 * math.log10(d3) + 20 * math.log10(2e9) - 147.55
    model = channel.LOS_CHANNEL_MODELS["al-hourani"]
    params = channel.AL_HOURANI_ENVIRONMENTS["dense-urban"]
    assert model.los_db(uav, users, 2e9, params)[0, 0] == pytest.approx(fspl + 1.6, rel=1e-13)
    assert model.nlos_db(uav, users, 2e9, params)[0, 0] == pytest.approx(fspl + 23, rel=1e-13)


def test_thermal_noise_by_hand() -> None:
    # -174 dBm/Hz + 9 dB over 2 MHz: 10^(-19.5) W/Hz x 2e6 Hz = 6.3246e-14 W (-101.0 dBm).
    s = load(users=USERS)
    assert s.users[0].noise_w == pytest.approx(6.3246e-14, rel=1e-4)
    assert s.users[2].noise_w == pytest.approx(10 ** -20 * 3e6, rel=1e-12)  # NF defaults to 0
    given = [dict(u) for u in USERS]
    for u in given:
        u["noise_w"] = noise_w(u)
        u.pop("noise_psd_dbm_hz", None)
        u.pop("noise_figure_db", None)
    other = load(users=given)
    assert np.allclose(s.reward_field(), other.reward_field(), rtol=1e-13, atol=0)
    again = Scenario.from_toml(s.to_toml())
    assert again == s
    assert "noise_w" not in s.to_dict()["users"][0]
    assert s.to_dict()["users"][0]["noise_figure_db"] == 9.0


# ---------------------------------------------------------------------------------------------
# A file without the new keys: the rate field of before, bit for bit
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["paper-env1", "paper-env2"])
def test_free_space_field_is_bit_for_bit_the_vectorised_eq_1(name: str) -> None:
    s = Scenario.load(name)
    assert s.los_mode == "los"
    assert s.channel_los is None
    w, h = s.cell_size_m
    xs = s.x_m[0] + (np.arange(s.cells[0]) + 0.5) * w
    ys = s.y_m[0] + (np.arange(s.cells[1]) + 0.5) * h
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    uav = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, s.altitude_m)], axis=1)
    users = np.array([[*u.position_m, 0.0] for u in s.users])
    diff = uav[:, None, :] - users[None, :, :]
    d = np.sqrt(np.sum(diff * diff, axis=-1))
    loss = 20.0 * np.log10(d) + 20.0 * np.log10(s.carrier_hz) + (-147.55)
    power = np.array([u.power_w for u in s.users])
    noise = np.array([u.noise_w for u in s.users])
    band = np.array([u.bandwidth_hz for u in s.users])
    gamma = power / (noise * np.power(10.0, loss / 10.0))
    rates = band * (np.log1p(gamma) / np.log(2.0))
    assert np.array_equal(s.user_rate_field(), rates.reshape(*s.cells, len(s.users)))
    assert np.array_equal(s.reward_field(), np.sum(rates, axis=-1).reshape(s.cells))
    assert set(s.to_dict()["channel"]) == {"model", "carrier_hz", "bandwidth_hz"}


# ---------------------------------------------------------------------------------------------
# The registry's second form
# ---------------------------------------------------------------------------------------------
@pytest.fixture
def half_los_model() -> Iterator[str]:
    """A LoS model: PL_LoS 80 dB, PL_NLoS 100 dB, P_LoS 1/2 everywhere."""
    name = "test-half-los"

    @channel.register_los_channel_model(name)
    class Half:
        def los_db(self, uav: Any, users: Any, f: float, params: Any) -> Any:
            return np.full((len(uav), len(users)), 80.0)

        def nlos_db(self, uav: Any, users: Any, f: float, params: Any) -> Any:
            return np.full((len(uav), len(users)), 100.0)

        def p_los(self, uav: Any, users: Any, f: float, params: Any) -> Any:
            return np.full((len(uav), len(users)), 0.5)

    yield name
    channel.unregister_channel_model(name)


def test_a_registered_los_model_serves_every_mode(half_los_model: str) -> None:
    user = {"position_m": [30.0, 50.0], "power_w": 1.0, "noise_w": 1e-9, "bandwidth_hz": 1e6}
    expected = {  # Gamma = 1e9 x 10^(-PL/10)
        "los": 1e6 * math.log2(1 + 10.0),
        "expected-path-loss": 1e6 * math.log2(1 + 1.0),
        "expected-rate": 0.5 * 1e6 * (math.log2(11.0) + math.log2(1.1)),
    }
    for mode, value in expected.items():
        s = load({"model": half_los_model, "los": mode}, [user])
        assert np.allclose(s.reward_field(), value, rtol=1e-13, atol=0)
    assert load({"model": half_los_model}, [user]).los_mode == "expected-path-loss"
    assert channel.los_modes(half_los_model) == channel.LOS_MODES
    assert channel.los_modes("free-space") == ("los",)
    with pytest.raises(ValueError, match="already registered"):
        channel.register_channel_model(half_los_model)
    with pytest.raises(ValueError, match="already registered"):
        channel.register_los_channel_model("free-space")


def test_a_los_model_lacking_a_part_is_refused() -> None:
    class Partial:
        def los_db(self, *a: Any) -> Any: ...

    with pytest.raises(TypeError, match="needs a callable nlos_db"):
        channel.register_los_channel_model("test-partial")(Partial)
    assert "test-partial" not in channel.model_names()


def test_a_los_model_returning_non_finite_values_names_the_user_and_cell() -> None:
    name = "test-nan-p-los"

    @channel.register_los_channel_model(name)
    class Bad:
        def los_db(self, uav: Any, users: Any, f: float, params: Any) -> Any:
            return np.full((len(uav), len(users)), 80.0)

        nlos_db = los_db

        def p_los(self, uav: Any, users: Any, f: float, params: Any) -> Any:
            return np.full((len(uav), len(users)), np.nan)

    try:
        with pytest.raises(ScenarioError, match=r"users\[0\]: non-finite path loss nan"):
            load({"model": name})
    finally:
        channel.unregister_channel_model(name)


# ---------------------------------------------------------------------------------------------
# Bad values through the command line: exit 2, one line naming the key and the value
# ---------------------------------------------------------------------------------------------
def _noise(**keys: Any) -> list[dict[str, Any]]:
    users = [dict(u) for u in Scenario.load("paper-env1").to_dict()["users"]]
    users[2] = {k: v for k, v in users[2].items() if k != "noise_w"} | keys
    return users


BAD = [
    (data(users=_noise(noise_w=1.0, noise_psd_dbm_hz=-174)),
     'users[2].noise_psd_dbm_hz = -174: give either users[2].noise_w or'),
    (data(users=_noise()), "missing required key users[2].noise_w"),
    (data(users=_noise(noise_w=1.0, noise_figure_db=9)),
     "users[2].noise_figure_db = 9: only with users[2].noise_psd_dbm_hz"),
    (data(users=_noise(noise_psd_dbm_hz=-174, noise_figure_db=-1)),
     "users[2].noise_figure_db = -1: must be >= 0"),
    (data(users=_noise(noise_psd_dbm_hz=-1e6)), "users[2].noise_psd_dbm_hz = -1000000.0: gives"),
    (data({"model": "3gpp-uma-av"}, altitude_m=20),
     'uav.altitude_m = 20: channel model "3gpp-uma-av" covers 22.5 m < H <= 300 m only'),
    (data({"model": "3gpp-uma-av"}, altitude_m=22.5), "uav.altitude_m = 22.5: channel model"),
    (data({"model": "3gpp-uma-av"}, altitude_m=300.5), "uav.altitude_m = 300.5: channel model"),
    (data({"model": "al-hourani", "environment": "rural"}),
     'channel.environment = "rural": must be one of "suburban", "urban", "dense-urban"'),
    (data({"model": "al-hourani"}), "missing required key channel.environment"),
    (data({"los": "expected-rate"}),
     'channel.los = "expected-rate": channel model "free-space" has no NLoS path loss'),
    (data({"model": "al-hourani", "environment": "urban", "los": "map"}),
     'channel.los = "map": needs a [map]'),
    (data({"los": "los-only"}), 'channel.los = "los-only": must be one of "los"'),
    (data({"environment": "urban"}),
     'channel.environment = "urban": only with channel.model = "al-hourani"'),
    (data({"model": "3gpp-uma-av", "eta_nlos_db": 20}),
     'channel.eta_nlos_db = 20: only with channel.model = "al-hourani"'),
    (data({"model": "al-hourani", "environment": "urban", "a": 0}), "channel.a = 0: must be > 0"),
    (data({"model": "al-hourani", "environment": "urban", "eta_los_db": -1}),
     "channel.eta_los_db = -1: must be >= 0 (dB)"),
]


@pytest.mark.parametrize(("scenario", "needle"), BAD, ids=[n[:40] for _, n in BAD])
def test_bad_channel_values_exit_2_with_one_line(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, scenario: dict[str, Any],
        needle: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(scenario), encoding="utf-8")
    code = cli.main(["scenario", "validate", str(path)])
    out, err = capsys.readouterr()
    assert_one_error_line(code, out, err, str(path), needle)


@pytest.mark.parametrize("altitude_m", [22.6, 100.0, 300.0])
def test_uma_av_accepts_its_altitudes(altitude_m: float) -> None:
    assert load({"model": "3gpp-uma-av"}, altitude_m=altitude_m).altitude_m == altitude_m
