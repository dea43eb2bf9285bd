"""The realistic-radio presets (urban-env1, uma-av-env1), the radio in ``scenario show``, and the
noise form of random sweep layouts.

The rate fields are recomputed here from the published formulas with plain loops (Al-Hourani's
S-curve and excess losses, 3GPP UMa-AV's path losses and P_LoS, the Rician expectation by
``scipy.integrate.quad`` over the noncentral chi-square density), not from the package.
"""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest
from scipy import integrate, special, stats

import uavqirl
from tests.shared import ALGORITHMS
from uavqirl.cli import app as cli
from uavqirl.experiments.sweeps.sweepfile import random_layouts
from uavqirl.model.scenarios.scenario import Scenario, preset_names, preset_text

REALISTIC = ("urban-env1", "urban-env1-rayleigh", "urban-env1-rayleigh-sampled", "uma-av-env1",
             "uma-av-env1-sampled")
SIGMA2_W = 10 ** ((-174.0 + 9.0 - 30.0) / 10) * 2e6  # thermal noise + 9 dB NF over 2 MHz
F_HZ = 2e9
H_M = 100.0
USERS_M = [(30, 50), (70, 150), (110, 90), (170, 130), (150, 30)]  # paper-env1's layout


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _geometry(cell: tuple[int, int], user: tuple[float, float]) -> tuple[float, float]:
    cx, cy = 20 * cell[0] + 10, 20 * cell[1] + 10
    d2 = math.hypot(cx - user[0], cy - user[1])
    return d2, math.sqrt(d2 * d2 + H_M * H_M)


def _fspl(d3: float) -> float:
    return 20 * math.log10(d3) + 20 * math.log10(F_HZ) - 147.55


def _rate(loss_db: float) -> float:
    return 2e6 * math.log2(1 + 0.1 * 10 ** (-loss_db / 10) / SIGMA2_W)


URBAN_ETA_LOS_DB, URBAN_ETA_NLOS_DB = 1.0, 20.0


def _urban_links(cell: tuple[int, int]) -> list[tuple[float, float]]:
    """(FSPL in dB, P_LoS) of each user's link under Al-Hourani urban (a 9.61, b 0.16)."""
    a, b = 9.61, 0.16
    links = []
    for user in USERS_M:
        d2, d3 = _geometry(cell, user)
        theta = math.degrees(math.atan2(H_M, d2))
        links.append((_fspl(d3), 1 / (1 + a * math.exp(-b * (theta - a)))))
    return links


def urban_rate(cell: tuple[int, int]) -> float:
    """Al-Hourani urban, expected path loss (dB), summed over the users."""
    return sum(_rate(fspl + p * URBAN_ETA_LOS_DB + (1 - p) * URBAN_ETA_NLOS_DB)
               for fspl, p in _urban_links(cell))


def urban_rayleigh_rate(cell: tuple[int, int]) -> float:
    """Al-Hourani urban, expected rate over LoS/NLoS, Rayleigh: w e^(1/a) E1(1/a) / ln 2."""
    total = 0.0
    for fspl, p in _urban_links(cell):
        for share, eta in ((p, URBAN_ETA_LOS_DB), (1 - p, URBAN_ETA_NLOS_DB)):
            snr = 0.1 * 10 ** (-(fspl + eta) / 10) / SIGMA2_W
            total += share * 2e6 * math.exp(1 / snr) * float(special.exp1(1 / snr)) / math.log(2)
    return total


def _rician_rate(loss_db: float, k_db: float) -> float:
    """E_g[w log2(1 + snr g)], g = |h|^2 of unit mean: 2 (K + 1) g ~ ncx2(2, 2K)."""
    k = 10 ** (k_db / 10)
    snr = 0.1 * 10 ** (-loss_db / 10) / SIGMA2_W
    dist = stats.ncx2(2, 2 * k, scale=1 / (2 * (k + 1)))
    value, _ = integrate.quad(lambda g: 2e6 * math.log2(1 + snr * g) * dist.pdf(g), 0, np.inf,
                              epsabs=0, epsrel=1e-11, limit=200)
    return float(value)


def uma_av_rate(cell: tuple[int, int]) -> float:
    """3GPP UMa-AV at H = 100 m, expected rate over LoS/NLoS, Rician K = 10 dB."""
    f_ghz = F_HZ / 1e9
    lg_h = math.log10(H_M)
    d1 = max(460 * lg_h - 700, 18)
    p1 = 4300 * lg_h - 3800
    total = 0.0
    for user in USERS_M:
        d2, d3 = _geometry(cell, user)
        p = 1.0 if d2 <= d1 else d1 / d2 + math.exp(-d2 / p1) * (1 - d1 / d2)
        los = 28.0 + 22 * math.log10(d3) + 20 * math.log10(f_ghz)
        nlos = (-17.5 + (46 - 7 * lg_h) * math.log10(d3)
                + 20 * math.log10(40 * math.pi * f_ghz / 3))
        total += p * _rician_rate(los, 10.0) + (1 - p) * _rician_rate(nlos, 10.0)
    return total


# ---------------------------------------------------------------------------------------------
# The presets
# ---------------------------------------------------------------------------------------------
def test_realistic_presets_are_listed_and_share_paper_env1s_world() -> None:
    assert set(REALISTIC) <= set(preset_names())
    paper = Scenario.load("paper-env1")
    for name in REALISTIC:
        s = Scenario.load(name)
        assert s.name == name
        assert [u.position_m for u in s.users] == USERS_M
        assert (s.cells, s.x_m, s.y_m, s.altitude_m, s.max_steps, s.start_cell,
                s.destination_cell, s.carrier_hz, s.bandwidth_hz, s.destination_factor) == (
            paper.cells, paper.x_m, paper.y_m, paper.altitude_m, paper.max_steps,
            paper.start_cell, paper.destination_cell, paper.carrier_hz, paper.bandwidth_hz,
            paper.destination_factor)
        for u in s.users:
            assert (u.power_w, u.noise_psd_dbm_hz, u.noise_figure_db) == (0.1, -174.0, 9.0)
            assert u.noise_w == pytest.approx(SIGMA2_W, rel=1e-12)
        assert Scenario.from_toml(s.to_toml()) == s  # round trip: it validates as written


def test_urban_env1_radio_keys() -> None:
    s = Scenario.load("urban-env1")
    assert (s.channel_model, s.channel_environment, s.los_mode, s.fading) == (
        "al-hourani", "urban", "expected-path-loss", "none")


def test_uma_av_env1_radio_keys() -> None:
    s = Scenario.load("uma-av-env1")
    assert (s.channel_model, s.los_mode, s.fading, s.rician_k_db, s.fading_rewards) == (
        "3gpp-uma-av", "expected-rate", "rician", 10.0, "expected")


@pytest.mark.parametrize(("name", "formula"), [
    ("urban-env1", urban_rate), ("urban-env1-rayleigh", urban_rayleigh_rate),
    ("urban-env1-rayleigh-sampled", urban_rayleigh_rate), ("uma-av-env1", uma_av_rate),
    ("uma-av-env1-sampled", uma_av_rate)])
@pytest.mark.parametrize("cell", [(0, 9), (5, 4), (9, 3)])
def test_rate_field_matches_the_formulas(name: str, formula: object, cell: tuple[int, int]
                                         ) -> None:
    s = Scenario.load(name)
    assert callable(formula)
    assert s.reward_field()[cell] == pytest.approx(formula(cell), rel=1e-7)


def test_field_shapes_against_paper_env1() -> None:
    """Min/max ratio and peak of each field (recorded here; docs/scenario.md quotes them)."""
    shapes = {}
    for name in ("paper-env1", *REALISTIC):
        f = Scenario.load(name).reward_field()
        peak = np.unravel_index(int(np.argmax(f)), f.shape)
        low = np.unravel_index(int(np.argmin(f)), f.shape)
        shapes[name] = (round(float(f.min() / f.max()), 3), (int(peak[0]), int(peak[1])),
                        (int(low[0]), int(low[1])))
    print(shapes)
    assert shapes == {"paper-env1": (0.499, (5, 4), (0, 9)),
                      "urban-env1": (0.830, (5, 4), (0, 9)),
                      "urban-env1-rayleigh": (0.821, (5, 4), (0, 9)),
                      "urban-env1-rayleigh-sampled": (0.821, (5, 4), (0, 9)),
                      "uma-av-env1": (0.912, (5, 4), (0, 9)),
                      "uma-av-env1-sampled": (0.912, (5, 4), (0, 9))}


@pytest.mark.parametrize("name", REALISTIC)
def test_planner_on_realistic_presets(name: str) -> None:
    s = Scenario.load(name)
    best = uavqirl.plan(s, "esutr")
    assert best.reached_destination
    field = s.reward_field()
    assert field.min() <= best.value <= field.max()
    ret = uavqirl.plan(s, "return", "paper")
    assert ret.value >= best.value  # the paper formulation's optimum flies every step


@pytest.mark.slow
@pytest.mark.parametrize("name", REALISTIC)
@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_training_on_realistic_presets(name: str, algorithm: str, formulation: str) -> None:
    result = uavqirl.train(name, algorithm, episodes=200, seed=0, formulation=formulation)
    last = result.checkpoints[-1]
    assert (last["episode"], result.episodes_done) == (200, 200)
    assert 0.0 <= last["quality"] <= 1.0
    print(name, algorithm, formulation, "quality", last["quality"])


# ---------------------------------------------------------------------------------------------
# scenario show: the radio
# ---------------------------------------------------------------------------------------------
def test_show_prints_the_radio_of_urban_env1(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "scenario", "show", "urban-env1")
    assert (code, err) == (0, "")
    assert "channel      al-hourani, carrier 2e+09 Hz" in out
    assert "los          expected-path-loss (the model's default)" in out
    assert ("environment  urban: a 9.61, b 0.16 1/deg, eta_LoS 1 dB, eta_NLoS 20 dB"
            in out)
    assert "fading       none (rewards: expected)" in out
    assert "shadowing" not in out
    assert max(len(line) for line in out.splitlines()) <= 100
    noise_rows = [line for line in out.splitlines() if "dBm/Hz" in line]
    assert len(noise_rows) == 5
    for k, line in enumerate(noise_rows):
        assert line.split()[0] == str(k)
        assert "-174 dBm/Hz + NF 9 dB over 2e+06 Hz" in line
        assert float(line.split()[-1]) == pytest.approx(SIGMA2_W, rel=1e-5)


def test_show_prints_fading_and_shadowing(capsys: pytest.CaptureFixture[str],
                                          tmp_path: object) -> None:
    code, out, _ = run(capsys, "scenario", "show", "uma-av-env1")
    assert code == 0
    assert "los          expected-rate\n" in out
    assert "fading       rician, K 10 dB (rewards: expected)" in out
    assert "environment" not in out
    text = preset_text("urban-env1").replace(
        'environment = "urban"\n', 'environment = "urban"\nshadowing_db = 6.0\n'
        'shadowing_correlation_m = 50.0\nshadowing_seed = 3\n')
    from pathlib import Path
    path = Path(str(tmp_path)) / "shadowed.toml"
    path.write_text(text, encoding="utf-8")
    code, out, _ = run(capsys, "scenario", "show", str(path))
    assert code == 0
    assert "shadowing    sigma 6 dB, correlation 50 m, seed 3" in out


def test_show_paper_preset_keeps_its_lines(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "scenario", "show", "paper-env1")
    assert code == 0
    assert "channel      free-space, carrier 2e+09 Hz, bandwidth 1e+07 Hz" in out
    assert "los          los (the model's default)" in out
    assert "  user  position (m)  cell    power (W)  noise (W)  bandwidth (Hz)" in out
    assert "  user  noise as given  sigma^2 (W)" in out
    assert "environment" not in out
    assert "shadowing" not in out


@pytest.mark.parametrize("name", ["paper-env1", *REALISTIC])
def test_show_json_radio(capsys: pytest.CaptureFixture[str], name: str) -> None:
    code, out, _ = run(capsys, "scenario", "show", name, "--json")
    assert code == 0
    data = json.loads(out)
    s = Scenario.load(name)
    assert data["users"] == tomllib.loads(preset_text(name))["users"]  # noise as given
    radio = data["radio"]
    assert radio["noise_w"] == [u.noise_w for u in s.users]
    expected: dict[str, dict[str, object]] = {
        "paper-env1": {"model": "free-space", "los": "los", "fading": "none",
                       "fading_rewards": "expected"},
        "urban-env1": {"model": "al-hourani", "environment": "urban",
                       "parameters": {"a": 9.61, "b": 0.16, "eta_los_db": 1.0,
                                      "eta_nlos_db": 20.0},
                       "los": "expected-path-loss", "fading": "none",
                       "fading_rewards": "expected"},
        "urban-env1-rayleigh": {"model": "al-hourani", "environment": "urban",
                                "parameters": {"a": 9.61, "b": 0.16, "eta_los_db": 1.0,
                                               "eta_nlos_db": 20.0},
                                "los": "expected-rate", "fading": "rayleigh",
                                "fading_rewards": "expected"},
        "uma-av-env1": {"model": "3gpp-uma-av", "los": "expected-rate", "fading": "rician",
                        "rician_k_db": 10.0, "fading_rewards": "expected"},
    }
    for twin in ("urban-env1-rayleigh", "uma-av-env1"):
        expected[f"{twin}-sampled"] = {**expected[twin], "fading_rewards": "sampled"}
    assert {k: v for k, v in radio.items() if k != "noise_w"} == expected[name]


# ---------------------------------------------------------------------------------------------
# Random layouts keep the noise form
# ---------------------------------------------------------------------------------------------
def test_random_layouts_keep_the_noise_psd() -> None:
    base = Scenario.load("urban-env1")  # w_0 = 2 MHz, B = 10 MHz
    for users, width in ((8, 1.25e6), (3, 2e6)):
        (layout,) = random_layouts(base, 1, users, seed=4)
        assert len(layout.users) == users
        for u in layout.users:
            assert (u.noise_psd_dbm_hz, u.noise_figure_db, u.bandwidth_hz) == (-174.0, 9.0,
                                                                                width)
            assert u.noise_w == pytest.approx(10 ** ((-174.0 + 9.0 - 30.0) / 10) * width,
                                              rel=1e-12)


def test_random_layouts_keep_noise_w() -> None:
    base = Scenario.load("paper-env1")
    (layout,) = random_layouts(base, 1, 8, seed=4)
    for u in layout.users:
        assert (u.noise_w, u.noise_psd_dbm_hz, u.noise_figure_db) == (1.0, None, None)
