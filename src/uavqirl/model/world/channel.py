"""Channel model: path loss (eq. 1), SNR (eq. 2) and uplink rates, vectorised over cells and users.

Channel models sit behind a small registry. A model is a function

    path_loss_db(uav_xyz, users_xyz, carrier_hz) -> ndarray

taking UAV positions of shape ``(M, 3)`` and ground-user positions of shape ``(K, 3)`` (metres)
and returning the path loss in dB, shape ``(M, K)``. Add one with::

    from uavqirl.model.world.channel import register_channel_model

    @register_channel_model("my-model")
    def my_path_loss_db(uav_xyz, users_xyz, carrier_hz):
        ...

after which a scenario may say ``[channel] model = "my-model"`` (the model must be registered
before the scenario is loaded: validation checks the name). ``unregister_channel_model`` removes
one again (tests, notebooks). A model must return finite values of shape ``(M, K)``
(`NonFinitePathLoss` otherwise); the rates are then ``w_k log2(1 + Gamma_k)`` whatever the model.
Extreme but finite inputs can still give infinite rates (Gamma overflows); the scenario loader
refuses those, naming the user and the cell.

Models with line of sight (LoS) register in a second form: an object (or a class, which is
instantiated) with three functions of ``(uav_xyz, users_xyz, carrier_hz, params)``, each
returning shape ``(M, K)``: ``los_db`` (PL_LoS in dB), ``nlos_db`` (PL_NLoS in dB) and ``p_los``
(the LoS probability in [0, 1]); ``params`` holds the model's parameters (a mapping of names to
numbers, empty for a model without any). It may also define ``altitude_problem(altitude_m)``,
returning a one-line reason for an altitude the model does not cover, else None::

    from uavqirl.model.world.channel import register_los_channel_model

    @register_los_channel_model("my-los-model")
    class MyModel:
        def los_db(self, uav_xyz, users_xyz, carrier_hz, params): ...
        def nlos_db(self, uav_xyz, users_xyz, carrier_hz, params): ...
        def p_los(self, uav_xyz, users_xyz, carrier_hz, params): ...

Such a model supports the LoS modes of `LOS_MODES` (``los``: PL_LoS on every link;
``expected-path-loss``: PL = P_LoS PL_LoS + (1 - P_LoS) PL_NLoS in dB; ``expected-rate``: the
rate P_LoS rate(PL_LoS) + (1 - P_LoS) rate(PL_NLoS)); a path-loss function supports ``los``
only. Built in: ``free-space`` (a path-loss function), ``al-hourani`` and ``3gpp-uma-av``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, NamedTuple, Protocol

import numpy as np

from uavqirl.model.arrays import BoolArray, FloatArray
from uavqirl.model.world import fading as fading_models

PathLossModel = Callable[[FloatArray, FloatArray, float], FloatArray]


class NonFinitePathLoss(ValueError):
    """A channel model returned a non-finite path loss (e.g. a UAV at distance 0 from a user).

    ``position`` and ``user`` index the first such entry (UAV position, ground user) and
    ``value`` is its path loss in dB, so that a caller can name the cell and the user.
    """

    def __init__(self, model: str, position: int, user: int, value: float) -> None:
        self.model = model
        self.position = position
        self.user = user
        self.value = value
        super().__init__(f"channel model {model!r} returned a non-finite path loss "
                         f"({value!r} dB) for UAV position {position} and user {user}")

CHANNEL_MODELS: dict[str, PathLossModel] = {}
"""The path-loss functions by name (LoS only)."""


class LosChannelModel(Protocol):
    """A model with LoS and NLoS path losses and a LoS probability (each shape (M, K))."""

    def los_db(self, uav_xyz: FloatArray, users_xyz: FloatArray, carrier_hz: float,
               params: Mapping[str, float]) -> FloatArray:
        """PL_LoS in dB."""

    def nlos_db(self, uav_xyz: FloatArray, users_xyz: FloatArray, carrier_hz: float,
                params: Mapping[str, float]) -> FloatArray:
        """PL_NLoS in dB."""

    def p_los(self, uav_xyz: FloatArray, users_xyz: FloatArray, carrier_hz: float,
              params: Mapping[str, float]) -> FloatArray:
        """P_LoS, in [0, 1]."""


LOS_CHANNEL_MODELS: dict[str, LosChannelModel] = {}
"""The models with LoS and NLoS path losses and a LoS probability, by name."""

LOS_MODES: tuple[str, ...] = ("los", "expected-path-loss", "expected-rate", "map")
"""How line of sight enters the rate (``map`` needs a city map: decided per link)."""

# Free-space constant of eq. (1): 20 lg(4 pi / c) = -147.55 dB (d in m, f in Hz).
FREE_SPACE_CONSTANT_DB = -147.55


def _check_new_name(name: str) -> None:
    if not isinstance(name, str) or not name:
        raise ValueError(f"a channel model's name must be a non-empty string, not {name!r}")
    if name in CHANNEL_MODELS or name in LOS_CHANNEL_MODELS:
        raise ValueError(f"channel model {name!r} is already registered "
                         "(unregister_channel_model removes it)")


def register_channel_model(name: str) -> Callable[[PathLossModel], PathLossModel]:
    """Register a path-loss model under ``name`` (a decorator); names must be new."""
    _check_new_name(name)

    def decorator(model: PathLossModel) -> PathLossModel:
        if name in CHANNEL_MODELS or name in LOS_CHANNEL_MODELS:
            raise ValueError(f"channel model {name!r} is already registered "
                             "(unregister_channel_model removes it)")
        if not callable(model):
            raise TypeError(f"channel model {name!r} must be callable, not {model!r}")
        CHANNEL_MODELS[name] = model
        return model

    return decorator


def register_los_channel_model(name: str) -> Callable[[Any], Any]:
    """Register a model with ``los_db``, ``nlos_db`` and ``p_los`` under ``name`` (a decorator).

    The decorated object is a class (instantiated without arguments) or an instance; names
    must be new across both forms of model.
    """
    _check_new_name(name)

    def decorator(model: Any) -> Any:
        _check_new_name(name)
        instance = model() if isinstance(model, type) else model
        for part in ("los_db", "nlos_db", "p_los"):
            if not callable(getattr(instance, part, None)):
                raise TypeError(f"channel model {name!r} needs a callable {part}, "
                                f"which {model!r} lacks")
        LOS_CHANNEL_MODELS[name] = instance
        return model

    return decorator


def unregister_channel_model(name: str) -> None:
    """Remove a registered model of either form (KeyError if there is none of that name)."""
    if name in CHANNEL_MODELS:
        del CHANNEL_MODELS[name]
    elif name in LOS_CHANNEL_MODELS:
        del LOS_CHANNEL_MODELS[name]
    else:
        raise KeyError(f"no channel model {name!r} is registered")


def model_names() -> list[str]:
    """Every registered model's name, of both forms, sorted."""
    return sorted([*CHANNEL_MODELS, *LOS_CHANNEL_MODELS])


def los_modes(model: str) -> tuple[str, ...]:
    """The LoS modes a registered model supports (``los`` only for a path-loss function)."""
    return LOS_MODES if model in LOS_CHANNEL_MODELS else ("los",)


def default_los_mode(model: str) -> str:
    """The LoS mode a scenario without ``channel.los`` uses (without a city map)."""
    return "expected-path-loss" if model in LOS_CHANNEL_MODELS else "los"


def altitude_problem(model: str, altitude_m: float) -> str | None:
    """Why a registered model does not cover the altitude, or None where it does."""
    check = getattr(LOS_CHANNEL_MODELS.get(model), "altitude_problem", None)
    return check(altitude_m) if callable(check) else None


def distances_m(uav_xyz: FloatArray, users_xyz: FloatArray) -> FloatArray:
    """Euclidean distances d_fk between UAV positions (M, 3) and users (K, 3): shape (M, K)."""
    diff = uav_xyz[:, None, :] - users_xyz[None, :, :]
    return np.asarray(np.sqrt(np.sum(diff * diff, axis=-1)), dtype=np.float64)


@register_channel_model("free-space")
def free_space_path_loss_db(
    uav_xyz: FloatArray, users_xyz: FloatArray, carrier_hz: float
) -> FloatArray:
    """Eq. (1): PL_dB = 20 lg d + 20 lg f - 147.55 (line-of-sight free-space loss)."""
    d = distances_m(uav_xyz, users_xyz)
    with np.errstate(divide="ignore"):  # d = 0 gives -inf, which user_rates_bps refuses
        return np.asarray(
            20.0 * np.log10(d) + 20.0 * np.log10(carrier_hz) + FREE_SPACE_CONSTANT_DB,
            dtype=np.float64,
        )


def horizontal_distances_m(uav_xyz: FloatArray, users_xyz: FloatArray) -> FloatArray:
    """Horizontal distances d2D between UAV positions (M, 3) and users (K, 3): shape (M, K)."""
    diff = uav_xyz[:, None, :2] - users_xyz[None, :, :2]
    return np.asarray(np.sqrt(np.sum(diff * diff, axis=-1)), dtype=np.float64)


def heights_m(uav_xyz: FloatArray, users_xyz: FloatArray) -> FloatArray:
    """The UAV's height above each user, z_UAV - z_user: shape (M, K)."""
    return np.asarray(uav_xyz[:, None, 2] - users_xyz[None, :, 2], dtype=np.float64)


def elevation_deg(uav_xyz: FloatArray, users_xyz: FloatArray) -> FloatArray:
    """Elevation angle theta = atan2(height, d2D) in degrees seen from each user: (M, K)."""
    return np.asarray(np.degrees(np.arctan2(heights_m(uav_xyz, users_xyz),
                                            horizontal_distances_m(uav_xyz, users_xyz))),
                      dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# Al-Hourani, Kandeepan and Lardner (IEEE Wireless Communications Letters, 2014)
# ---------------------------------------------------------------------------------------------
AL_HOURANI_ENVIRONMENTS: dict[str, dict[str, float]] = {
    "suburban": {"a": 4.88, "b": 0.43, "eta_los_db": 0.1, "eta_nlos_db": 21.0},
    "urban": {"a": 9.61, "b": 0.16, "eta_los_db": 1.0, "eta_nlos_db": 20.0},
    "dense-urban": {"a": 12.08, "b": 0.11, "eta_los_db": 1.6, "eta_nlos_db": 23.0},
    "highrise": {"a": 27.23, "b": 0.08, "eta_los_db": 2.3, "eta_nlos_db": 34.0},
}
"""The S-curve parameters a, b and the excess losses eta_LoS, eta_NLoS (dB) per environment."""


def al_hourani_parameters(environment: str, overrides: Mapping[str, float | None]
                          ) -> dict[str, float]:
    """An environment's (a, b, eta_los_db, eta_nlos_db), with the given (non-None) overrides."""
    try:
        params = dict(AL_HOURANI_ENVIRONMENTS[environment])
    except KeyError:
        known = ", ".join(AL_HOURANI_ENVIRONMENTS)
        raise ValueError(f"unknown environment {environment!r} (known: {known})") from None
    for name, value in overrides.items():
        if name not in params:
            raise ValueError(f"al-hourani has no parameter {name!r}")
        if value is not None:
            params[name] = float(value)
    return params


@register_los_channel_model("al-hourani")
class AlHourani:
    """PL_LoS = FSPL + eta_LoS, PL_NLoS = FSPL + eta_NLoS, P_LoS = 1/(1 + a e^(-b (theta - a)))."""

    def los_db(self, uav_xyz: FloatArray, users_xyz: FloatArray, carrier_hz: float,
               params: Mapping[str, float]) -> FloatArray:
        """Free-space loss plus the mean LoS excess loss eta_LoS."""
        return free_space_path_loss_db(uav_xyz, users_xyz, carrier_hz) + params["eta_los_db"]

    def nlos_db(self, uav_xyz: FloatArray, users_xyz: FloatArray, carrier_hz: float,
                params: Mapping[str, float]) -> FloatArray:
        """Free-space loss plus the mean NLoS excess loss eta_NLoS."""
        return free_space_path_loss_db(uav_xyz, users_xyz, carrier_hz) + params["eta_nlos_db"]

    def p_los(self, uav_xyz: FloatArray, users_xyz: FloatArray, carrier_hz: float,
              params: Mapping[str, float]) -> FloatArray:
        """The S-curve in the elevation angle theta (degrees)."""
        a, b = params["a"], params["b"]
        theta = elevation_deg(uav_xyz, users_xyz)
        with np.errstate(over="ignore"):  # a huge exponent gives P_LoS = 0, as it should
            return np.asarray(1.0 / (1.0 + a * np.exp(-b * (theta - a))), dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# 3GPP TR 36.777 (2017), Annex B: urban macro with an aerial vehicle (UMa-AV)
# ---------------------------------------------------------------------------------------------
UMA_AV_ALTITUDE_M = (22.5, 300.0)
"""The UAV heights the UMa-AV aerial model covers: 22.5 m < H <= 300 m."""


@register_los_channel_model("3gpp-uma-av")
class UmaAv:
    """The UMa-AV path losses and LoS probability for 22.5 m < H <= 300 m (f in GHz)."""

    def altitude_problem(self, altitude_m: float) -> str | None:
        """The model covers 22.5 m < H <= 300 m only."""
        low, high = UMA_AV_ALTITUDE_M
        if low < altitude_m <= high:
            return None
        return f"channel model \"3gpp-uma-av\" covers {low:g} m < H <= {high:g} m only"

    def los_db(self, uav_xyz: FloatArray, users_xyz: FloatArray, carrier_hz: float,
               params: Mapping[str, float]) -> FloatArray:
        """PL_LoS = 28.0 + 22 lg d3D + 20 lg f_GHz."""
        d = distances_m(uav_xyz, users_xyz)
        with np.errstate(divide="ignore"):
            return np.asarray(28.0 + 22.0 * np.log10(d) + 20.0 * np.log10(carrier_hz / 1e9),
                              dtype=np.float64)

    def nlos_db(self, uav_xyz: FloatArray, users_xyz: FloatArray, carrier_hz: float,
                params: Mapping[str, float]) -> FloatArray:
        """PL_NLoS = -17.5 + (46 - 7 lg H) lg d3D + 20 lg(40 pi f_GHz / 3)."""
        d = distances_m(uav_xyz, users_xyz)
        h = heights_m(uav_xyz, users_xyz)
        f_ghz = carrier_hz / 1e9
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.asarray(-17.5 + (46.0 - 7.0 * np.log10(h)) * np.log10(d)
                              + 20.0 * np.log10(40.0 * np.pi * f_ghz / 3.0), dtype=np.float64)

    def p_los(self, uav_xyz: FloatArray, users_xyz: FloatArray, carrier_hz: float,
              params: Mapping[str, float]) -> FloatArray:
        """1 within d1 of the user, d1/d2D + e^(-d2D/p1) (1 - d1/d2D) beyond; 1 for H > 100 m."""
        d2 = horizontal_distances_m(uav_xyz, users_xyz)
        h = heights_m(uav_xyz, users_xyz)
        with np.errstate(divide="ignore", invalid="ignore"):
            lg_h = np.log10(h)
            d1 = np.maximum(460.0 * lg_h - 700.0, 18.0)
            p1 = 4300.0 * lg_h - 3800.0
            beyond = d1 / d2 + np.exp(-d2 / p1) * (1.0 - d1 / d2)
        p = np.where((h > 100.0) | (d2 <= d1), 1.0, beyond)
        return np.asarray(p, dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# SNR and rates
# ---------------------------------------------------------------------------------------------
def thermal_noise_w(psd_dbm_hz: float, noise_figure_db: float, bandwidth_hz: float) -> float:
    """Noise power sigma^2 = 10^((N0 + NF - 30) / 10) w in W (N0 in dBm/Hz, NF in dB, w in Hz)."""
    with np.errstate(over="ignore", under="ignore"):
        return float(np.power(10.0, (psd_dbm_hz + noise_figure_db - 30.0) / 10.0) * bandwidth_hz)


def snr(path_loss_db: FloatArray, power_w: FloatArray, noise_w: FloatArray) -> FloatArray:
    """Eq. (2): Gamma_k = P_k / (sigma_k^2 10^(PL_k / 10)), broadcast over the last axis (users)."""
    return np.asarray(power_w / (noise_w * np.power(10.0, path_loss_db / 10.0)), dtype=np.float64)


def _checked(loss_db: Any, model: str, expected: tuple[int, int]) -> FloatArray:
    """A model's output as float64 of the expected shape, every entry finite."""
    loss = np.asarray(loss_db, dtype=np.float64)
    if loss.shape != expected:
        raise ValueError(f"channel model {model!r} returned shape {loss.shape}, "
                         f"expected {expected} (UAV positions x users)")
    bad = ~np.isfinite(loss)
    if bad.any():
        position, user = (int(i) for i in np.argwhere(bad)[0])
        raise NonFinitePathLoss(model, position, user, float(loss[position, user]))
    return loss


def rates_from_loss_bps(loss_db: FloatArray, power_w: FloatArray, noise_w: FloatArray,
                        bandwidth_hz: FloatArray, fading: str = "none",
                        rician_k_db: float | None = None) -> FloatArray:
    """w_k E_g[log2(1 + Gamma_k g)] in bit/s from path losses in dB (any shape, users last).

    Without fading (g = 1) that is w_k log2(1 + Gamma_k), where log1p keeps full precision
    (with the paper's numbers Gamma is about 1e-8); with fading the expectation is
    `uavqirl.model.world.fading.expected_log2_1p`. An SNR that overflows gives an infinite rate.
    """
    with np.errstate(over="ignore", divide="ignore", under="ignore"):
        # Extreme but finite inputs overflow to inf here; the scenario loader refuses them.
        gamma = snr(loss_db, power_w, noise_w)
        if fading == "none":
            return np.asarray(bandwidth_hz * (np.log1p(gamma) / np.log(2.0)), dtype=np.float64)
        finite = np.isfinite(gamma)
        per_hz = np.full(gamma.shape, np.inf)
        per_hz[finite] = fading_models.expected_log2_1p(gamma[finite], fading, rician_k_db)
        return np.asarray(bandwidth_hz * per_hz, dtype=np.float64)


class LinkLosses(NamedTuple):
    """The path loss of every link (UAV position x user), in dB, as a LoS mode combines it.

    ``los_db`` is the loss a link has (shadowing included): the one loss under ``los`` and
    ``expected-path-loss`` (already averaged over the LoS states), the LoS state's under
    ``expected-rate``; ``nlos_db`` and ``p_los`` are the NLoS state's loss and the LoS
    probability under ``expected-rate``, None otherwise (one state: nothing to average after
    the rate).
    """

    los_db: FloatArray
    nlos_db: FloatArray | None
    p_los: FloatArray | None


def link_losses(
    uav_xyz: FloatArray,
    users_xyz: FloatArray,
    carrier_hz: float,
    model: str = "free-space",
    los: str | None = None,
    params: Mapping[str, float] | None = None,
    shadowing_db: FloatArray | None = None,
    los_map: BoolArray | None = None,
) -> LinkLosses:
    """Each link's path loss under a channel model and LoS mode (`LinkLosses`): shape (M, K).

    ``los`` is the LoS mode (None: the model's default, `default_los_mode`); ``params`` the
    model's parameters (LoS models only; empty by default). ``shadowing_db`` (shape (M, K),
    dB) is added to the path loss: after the averaging of ``expected-path-loss``, to PL_LoS
    and PL_NLoS each under ``expected-rate``, to the one state's loss under ``map``. Under
    ``map`` ``los_map`` (bool, shape (M, K)) says which links are in line of sight (a city
    map's geometric rule, `uavqirl.model.world.maps.line_of_sight`): PL_LoS there, PL_NLoS
    elsewhere. The one place a LoS mode is applied to losses:
    the expected rates (`user_rates_bps`) and the sampled-fading draws
    (`uavqirl.model.world.fading.FadingDraws`) both start from it.
    """
    def shadowed(loss_db: FloatArray) -> FloatArray:
        return loss_db if shadowing_db is None else loss_db + shadowing_db

    mode = default_los_mode(model) if los is None else los
    expected = (uav_xyz.shape[0], users_xyz.shape[0])
    if model in CHANNEL_MODELS:
        if mode != "los":
            raise ValueError(f"channel model {model!r} has no NLoS path loss: LoS mode "
                             f"{mode!r} needs a model with one (it supports 'los' only)")
        loss_db = _checked(CHANNEL_MODELS[model](uav_xyz, users_xyz, carrier_hz), model, expected)
        return LinkLosses(shadowed(loss_db), None, None)
    if model not in LOS_CHANNEL_MODELS:
        known = ", ".join(model_names())
        raise ValueError(f"unknown channel model {model!r} (known: {known})")
    if mode == "map" and los_map is None:
        raise ValueError("LoS mode 'map' needs each link's line of sight (los_map, from a "
                         "city map)")
    if mode not in LOS_MODES:
        raise ValueError(f"unknown LoS mode {mode!r} (modes: {', '.join(LOS_MODES)})")
    los_model = LOS_CHANNEL_MODELS[model]
    args = (uav_xyz, users_xyz, carrier_hz, dict(params or {}))
    los_db = _checked(los_model.los_db(*args), model, expected)
    if mode == "los":
        return LinkLosses(shadowed(los_db), None, None)
    nlos_db = _checked(los_model.nlos_db(*args), model, expected)
    if mode == "map":
        assert los_map is not None
        if np.shape(los_map) != expected:
            raise ValueError(f"los_map has shape {np.shape(los_map)}, expected {expected}")
        return LinkLosses(shadowed(np.where(los_map, los_db, nlos_db)), None, None)
    p = _checked(los_model.p_los(*args), model, expected)
    if mode == "expected-path-loss":
        return LinkLosses(shadowed(p * los_db + (1.0 - p) * nlos_db), None, None)
    return LinkLosses(shadowed(los_db), shadowed(nlos_db), p)


def user_rates_bps(
    uav_xyz: FloatArray,
    users_xyz: FloatArray,
    power_w: FloatArray,
    noise_w: FloatArray,
    bandwidth_hz: FloatArray,
    carrier_hz: float,
    model: str = "free-space",
    los: str | None = None,
    params: Mapping[str, float] | None = None,
    shadowing_db: FloatArray | None = None,
    fading: str = "none",
    rician_k_db: float | None = None,
    los_map: BoolArray | None = None,
) -> FloatArray:
    """Each user's uplink rate w_k log2(1 + Gamma_k) in bit/s at each UAV position: shape (M, K).

    The links' losses are `link_losses` (``los``, ``params``, ``shadowing_db`` and
    ``los_map`` as there).
    Under ``fading`` ("rayleigh", "rician" with ``rician_k_db``) each rate is the expectation
    over the fading, per LoS state under ``expected-rate``, whose rate is then
    P_LoS rate(PL_LoS) + (1 - P_LoS) rate(PL_NLoS).
    """
    losses = link_losses(uav_xyz, users_xyz, carrier_hz, model, los, params, shadowing_db,
                         los_map)

    def rate(loss_db: FloatArray) -> FloatArray:
        return rates_from_loss_bps(loss_db, power_w, noise_w, bandwidth_hz, fading, rician_k_db)

    if losses.nlos_db is None or losses.p_los is None:
        return rate(losses.los_db)
    p = losses.p_los
    los_rate = rate(losses.los_db)
    nlos_rate = rate(losses.nlos_db)
    with np.errstate(over="ignore", invalid="ignore"):
        return np.asarray(p * los_rate + (1.0 - p) * nlos_rate, dtype=np.float64)


def sum_rate_bps(user_rates: FloatArray) -> FloatArray:
    """The sum rate R = sum_k w_k log2(1 + Gamma_k) (problem 3's summand) over the last axis."""
    with np.errstate(over="ignore"):  # huge rates sum to inf; the scenario loader refuses it
        return np.asarray(np.sum(user_rates, axis=-1), dtype=np.float64)
