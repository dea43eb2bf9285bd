"""Shadowing and fading in the rate field: where the shadowing enters under each LoS mode, the
expected rate under fading (per LoS state under expected-rate), the keys and their errors."""

from __future__ import annotations

import math
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w
from scipy import integrate, special

from tests.cli_errors import assert_one_error_line
from uavqirl.cli import app as cli
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.world.shadowing import shadowing_fields

URBAN = (9.61, 0.16, 1.0, 20.0)  # Al-Hourani urban: a, b, eta_LoS, eta_NLoS
USERS = [
    {"position_m": [30.0, 50.0], "power_w": 0.1, "noise_psd_dbm_hz": -174.0,
     "noise_figure_db": 9.0, "bandwidth_hz": 2e6},
    {"position_m": [170.0, 20.0], "power_w": 1e-9, "noise_w": 1e-12, "bandwidth_hz": 1e6},
    {"position_m": [-400.0, 900.0], "power_w": 1e-6, "noise_psd_dbm_hz": -174.0,
     "bandwidth_hz": 3e6},
]
SHADOW = {"shadowing_db": 6.0, "shadowing_correlation_m": 50.0, "shadowing_seed": 7}


def data(channel: dict[str, Any] | None = None, users: list[dict[str, Any]] | None = None
         ) -> dict[str, Any]:
    d = Scenario.load("paper-env1").to_dict()
    d["channel"].update(channel or {})
    d["users"] = USERS if users is None else users
    return d


def load(**channel: Any) -> Scenario:
    return Scenario.from_dict(data(channel), source="test")


def noise_w(u: dict[str, Any]) -> float:
    if "noise_w" in u:
        return float(u["noise_w"])
    return 10 ** ((u["noise_psd_dbm_hz"] + u.get("noise_figure_db", 0.0) - 30) / 10) \
        * u["bandwidth_hz"]


def losses(s: Scenario, ix: int, iy: int, k: int, model: str) -> tuple[float, float, float]:
    """(PL_LoS, PL_NLoS, P_LoS) of one link, from the formulas."""
    u = s.users[k]
    x, y = s.cell_centre_m((ix, iy))
    d2 = math.hypot(x - u.position_m[0], y - u.position_m[1])
    d3 = math.hypot(d2, s.altitude_m)
    fspl = 20 * math.log10(d3) + 20 * math.log10(s.carrier_hz) - 147.55
    if model == "free-space":
        return fspl, math.nan, 1.0
    a, b, eta_l, eta_n = URBAN
    theta = math.degrees(math.atan2(s.altitude_m, d2))
    return fspl + eta_l, fspl + eta_n, 1 / (1 + a * math.exp(-b * (theta - a)))


def mean_snr(u: dict[str, Any], pl_db: float) -> float:
    return u["power_w"] / (noise_w(u) * 10 ** (pl_db / 10))


def no_fading(a: float) -> float:
    return math.log1p(a) / math.log(2)


def rayleigh(a: float) -> float:
    # E[log2(1 + a g)], g ~ Exp(1): e^(1/a) E1(1/a) / ln 2; for large x = 1/a the asymptotic
    # series e^x E1(x) = sum_n (-1)^n n! / x^(n+1) (e^x would overflow)
    x = 1 / a
    if x < 500:
        return float(special.exp1(x) * math.exp(x)) / math.log(2)
    return sum((-1) ** n * math.factorial(n) / x ** (n + 1) for n in range(8)) / math.log(2)


def rician_by_quad(a: float, k_db: float) -> float:
    k = 10 ** (k_db / 10)

    def density(g: float) -> float:  # |h|^2 with the LoS part K/(K+1), mean 1
        z = 2 * math.sqrt(k * (k + 1) * g)  # I0(z) = i0e(z) e^z, folded into the exponent
        return float((k + 1) * math.exp(-k - (k + 1) * g + z) * special.i0e(z))

    value, _ = integrate.quad(lambda g: math.log2(1 + a * g) * density(g), 0, math.inf,
                              limit=200, epsabs=0, epsrel=1e-10)
    return value


def reference(s: Scenario, ix: int, iy: int, k: int, model: str, mode: str,
              per_hz: Any) -> float:
    los, nlos, p = losses(s, ix, iy, k, model)
    shadow = float(s.shadowing_field()[ix, iy, k])
    u = USERS[k]

    def rate(pl: float) -> float:
        return u["bandwidth_hz"] * per_hz(mean_snr(u, pl + shadow))

    if mode == "los":
        return rate(los)
    if mode == "expected-path-loss":
        return rate(p * los + (1 - p) * nlos)  # shadowing after the averaging
    return p * rate(los) + (1 - p) * rate(nlos)  # shadowing on both states


def test_the_shadowing_field_is_the_users_fields_indexed_ix_iy_k() -> None:
    s = load(**SHADOW)
    fields = shadowing_fields(s.cells, s.cell_size_m, 6.0, 50.0, 7, len(USERS))
    for k in range(len(USERS)):
        assert np.array_equal(s.shadowing_field()[:, :, k], fields[k])
    assert float(np.std(s.shadowing_field())) > 1.0
    assert not np.any(load().shadowing_field())


@pytest.mark.parametrize(("model", "mode"), [
    ("free-space", "los"), ("al-hourani", "los"), ("al-hourani", "expected-path-loss"),
    ("al-hourani", "expected-rate")])
def test_shadowing_enters_the_path_loss_where_the_mode_says(model: str, mode: str) -> None:
    extra = {"environment": "urban"} if model == "al-hourani" else {}
    s = load(model=model, los=mode, **extra, **SHADOW)
    rates = s.user_rate_field()
    for ix in range(s.cells[0]):
        for iy in range(s.cells[1]):
            for k in range(len(USERS)):
                assert rates[ix, iy, k] == pytest.approx(
                    reference(s, ix, iy, k, model, mode, no_fading), rel=1e-11)


@pytest.mark.parametrize("mode", ["los", "expected-path-loss", "expected-rate"])
def test_rayleigh_rates_are_the_closed_form_per_state(mode: str) -> None:
    s = load(model="al-hourani", environment="urban", los=mode, fading="rayleigh", **SHADOW)
    rates = s.user_rate_field()
    for ix in range(s.cells[0]):
        for iy in range(s.cells[1]):
            for k in range(len(USERS)):
                assert rates[ix, iy, k] == pytest.approx(
                    reference(s, ix, iy, k, "al-hourani", mode, rayleigh), rel=1e-7)


@pytest.mark.parametrize("k_db", [0.0, 10.0])
def test_rician_rates_match_quadrature_of_the_density(k_db: float) -> None:
    s = load(model="al-hourani", environment="urban", los="expected-rate", fading="rician",
             rician_k_db=k_db)
    rates = s.user_rate_field()
    for ix, iy in [(0, 0), (1, 2), (9, 9), (5, 4)]:
        for k in range(len(USERS)):
            expected = reference(s, ix, iy, k, "al-hourani", "expected-rate",
                                 lambda a: rician_by_quad(a, k_db))
            assert rates[ix, iy, k] == pytest.approx(expected, rel=1e-7)


def test_fading_lowers_the_rate_as_jensen_says_and_more_los_fades_less() -> None:
    plain = load(model="al-hourani", environment="urban").user_rate_field()
    ray = load(model="al-hourani", environment="urban", fading="rayleigh").user_rate_field()
    rice = load(model="al-hourani", environment="urban", fading="rician",
                rician_k_db=10.0).user_rate_field()
    assert np.all(ray < plain)
    assert np.all((ray < rice) & (rice < plain))


def test_default_keys_write_and_load_as_without_them() -> None:
    named = load(shadowing_db=0.0, shadowing_correlation_m=0, shadowing_seed=0, fading="none",
                 fading_rewards="expected")
    plain = load()
    assert named == plain
    assert named.to_dict() == plain.to_dict()
    assert np.array_equal(named.reward_field(), plain.reward_field())
    written = load(fading="rician", rician_k_db=3.0, **SHADOW)
    again = Scenario.from_toml(written.to_toml())
    assert again == written
    assert np.array_equal(again.reward_field(), written.reward_field())
    assert written.to_dict()["channel"]["shadowing_seed"] == 7


BAD = [
    ({"shadowing_db": -1}, "channel.shadowing_db = -1: must be >= 0 (dB)"),
    ({"shadowing_correlation_m": -5.0}, "channel.shadowing_correlation_m = -5.0: must be >= 0"),
    ({"shadowing_seed": 1.5}, "channel.shadowing_seed = 1.5: must be an integer"),
    ({"shadowing_seed": -1}, "channel.shadowing_seed = -1: must be >= 0"),
    ({"fading": "nakagami"}, 'channel.fading = "nakagami": must be one of "none"'),
    ({"fading": "rician"}, 'channel.rician_k_db: required with channel.fading = "rician"'),
    ({"fading": "rayleigh", "rician_k_db": 6}, "channel.rician_k_db = 6: given with"),
    ({"rician_k_db": 6}, 'channel.rician_k_db = 6: given with channel.fading = "none"'),
    ({"fading_rewards": "sampled"}, 'channel.fading_rewards = "sampled": nothing to sample'),
]


@pytest.mark.parametrize(("channel", "needle"), BAD, ids=[n[:40] for _, n in BAD])
def test_bad_shadowing_and_fading_values_exit_2_with_one_line(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, channel: dict[str, Any],
        needle: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data(channel)), encoding="utf-8")
    code = cli.main(["scenario", "validate", str(path)])
    out, err = capsys.readouterr()
    assert_one_error_line(code, out, err, str(path), needle)


def test_a_pickled_scenario_recomputes_the_same_shadowed_faded_field() -> None:
    s = load(model="3gpp-uma-av", fading="rician", rician_k_db=5.0, **SHADOW)
    field = s.reward_field()
    again = pickle.loads(pickle.dumps(s))
    assert "_shadowing" not in again.__dict__
    assert again == s
    assert np.array_equal(again.reward_field(), field)
