"""Channel model: path loss (eq. 1), SNR (eq. 2) and uplink rates, vectorised over cells and users.

Channel models sit behind a small registry. A model is a function

    path_loss_db(uav_xyz, users_xyz, carrier_hz) -> ndarray

taking UAV positions of shape ``(M, 3)`` and ground-user positions of shape ``(K, 3)`` (metres)
and returning the path loss in dB, shape ``(M, K)``. Add one with::

    from uavqirl.model.channel import register_channel_model

    @register_channel_model("my-model")
    def my_path_loss_db(uav_xyz, users_xyz, carrier_hz):
        ...

after which a scenario may say ``[channel] model = "my-model"`` (the model must be registered
before the scenario is loaded: validation checks the name). ``unregister_channel_model`` removes
one again (tests, notebooks). A model must return finite values of shape ``(M, K)``
(`NonFinitePathLoss` otherwise); the rates are then ``w_k log2(1 + Gamma_k)`` whatever the model.
Extreme but finite inputs can still give infinite rates (Gamma overflows); the scenario loader
refuses those, naming the user and the cell.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from uavqirl.model.arrays import FloatArray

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

# Free-space constant of eq. (1): 20 lg(4 pi / c) = -147.55 dB (d in m, f in Hz).
FREE_SPACE_CONSTANT_DB = -147.55


def register_channel_model(name: str) -> Callable[[PathLossModel], PathLossModel]:
    """Register a path-loss model under ``name`` (a decorator); names must be new."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a channel model's name must be a non-empty string, not {name!r}")
    if name in CHANNEL_MODELS:
        raise ValueError(f"channel model {name!r} is already registered "
                         "(unregister_channel_model removes it)")

    def decorator(model: PathLossModel) -> PathLossModel:
        if name in CHANNEL_MODELS:
            raise ValueError(f"channel model {name!r} is already registered "
                             "(unregister_channel_model removes it)")
        if not callable(model):
            raise TypeError(f"channel model {name!r} must be callable, not {model!r}")
        CHANNEL_MODELS[name] = model
        return model

    return decorator


def unregister_channel_model(name: str) -> None:
    """Remove a registered model (KeyError if there is none of that name)."""
    if name not in CHANNEL_MODELS:
        raise KeyError(f"no channel model {name!r} is registered")
    del CHANNEL_MODELS[name]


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


def snr(path_loss_db: FloatArray, power_w: FloatArray, noise_w: FloatArray) -> FloatArray:
    """Eq. (2): Gamma_k = P_k / (sigma_k^2 10^(PL_k / 10)), broadcast over the last axis (users)."""
    return np.asarray(power_w / (noise_w * np.power(10.0, path_loss_db / 10.0)), dtype=np.float64)


def user_rates_bps(
    uav_xyz: FloatArray,
    users_xyz: FloatArray,
    power_w: FloatArray,
    noise_w: FloatArray,
    bandwidth_hz: FloatArray,
    carrier_hz: float,
    model: str = "free-space",
) -> FloatArray:
    """Each user's uplink rate w_k log2(1 + Gamma_k) in bit/s at each UAV position: shape (M, K).

    log1p keeps full precision: with the paper's numbers Gamma is about 1e-8.
    """
    try:
        path_loss = CHANNEL_MODELS[model]
    except KeyError:
        known = ", ".join(sorted(CHANNEL_MODELS))
        raise ValueError(f"unknown channel model {model!r} (known: {known})") from None
    loss_db = np.asarray(path_loss(uav_xyz, users_xyz, carrier_hz), dtype=np.float64)
    expected = (uav_xyz.shape[0], users_xyz.shape[0])
    if loss_db.shape != expected:
        raise ValueError(f"channel model {model!r} returned shape {loss_db.shape}, "
                         f"expected {expected} (UAV positions x users)")
    bad = ~np.isfinite(loss_db)
    if bad.any():
        position, user = (int(i) for i in np.argwhere(bad)[0])
        raise NonFinitePathLoss(model, position, user, float(loss_db[position, user]))
    with np.errstate(over="ignore", divide="ignore", under="ignore"):
        # Extreme but finite inputs overflow to inf here; the scenario loader refuses them.
        gamma = snr(loss_db, power_w, noise_w)
        return np.asarray(bandwidth_hz * (np.log1p(gamma) / np.log(2.0)), dtype=np.float64)


def sum_rate_bps(user_rates: FloatArray) -> FloatArray:
    """The sum rate R = sum_k w_k log2(1 + Gamma_k) (problem 3's summand) over the last axis."""
    with np.errstate(over="ignore"):  # huge rates sum to inf; the scenario loader refuses it
        return np.asarray(np.sum(user_rates, axis=-1), dtype=np.float64)
