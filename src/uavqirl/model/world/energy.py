"""The UAV's energy: how many steps an episode has, under a flight-time or a propulsion budget.

Two energy models (scenario key ``uav.energy_model``):

- ``flight-time``: the budget is a flight time E (s, ``uav.max_flight_s``) and every slot costs
  its length T: an episode has floor(E/T) steps.
- ``rotary-wing``: the budget is an energy E (J, ``uav.energy_j``) and every slot, a rebound
  included, costs the propulsion energy P(V) T of flight at the scenario's speed V: an episode
  has floor(E / (P(V) T)) steps. P(V) is the rotary-wing propulsion power of Zeng, Xu and Zhang,
  "Energy Minimization for Wireless Communication With Rotary-Wing UAV", IEEE Trans. Wireless
  Commun. 18(4), 2019, eq. (12):

  P(V) = P0 (1 + 3 V^2 / U_tip^2) + Pi (sqrt(1 + V^4 / (4 v0^4)) - V^2 / (2 v0^2))^(1/2)
         + 0.5 d0 rho s A V^3,

  with the blade profile power P0 = (delta / 8) rho s A Omega^3 R^3, the induced power in hover
  Pi = (1 + k) W^1.5 / sqrt(2 rho A) and the mean rotor induced velocity in hover
  v0 = sqrt(W / (2 rho A)). At V = 0 the power is the hover power P0 + Pi.

`budget_steps` is the one rule that turns a budget and a cost per step into a step count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

ENERGY_MODELS: tuple[str, ...] = ("flight-time", "rotary-wing")
"""The energy models; the first is the default."""

STEP_TOLERANCE = 1e-9
"""Added to budget / cost before the floor, so that, say, 0.7 s in slots of 0.1 s is 7 steps."""


@dataclass(frozen=True)
class RotaryWing:
    """The parameters of the rotary-wing propulsion power (defaults: Zeng, Xu, Zhang, Table I).

    Attributes
    ----------
    weight_n : float
        Aircraft weight W (N).
    air_density_kg_m3 : float
        Air density rho (kg/m^3).
    rotor_radius_m : float
        Rotor radius R (m).
    rotor_disc_area_m2 : float
        Rotor disc area A (m^2).
    blade_angular_velocity_rad_s : float
        Blade angular velocity Omega (rad/s).
    tip_speed_mps : float
        Tip speed of the rotor blade U_tip (m/s).
    rotor_solidity : float
        Rotor solidity s (dimensionless).
    fuselage_drag_ratio : float
        Fuselage drag ratio d0 (dimensionless).
    induced_power_correction : float
        Incremental correction factor to induced power k (dimensionless).
    profile_drag_coefficient : float
        Profile drag coefficient delta (dimensionless).
    """

    weight_n: float = 20.0
    air_density_kg_m3: float = 1.225
    rotor_radius_m: float = 0.4
    rotor_disc_area_m2: float = 0.503
    blade_angular_velocity_rad_s: float = 300.0
    tip_speed_mps: float = 120.0
    rotor_solidity: float = 0.05
    fuselage_drag_ratio: float = 0.6
    induced_power_correction: float = 0.1
    profile_drag_coefficient: float = 0.012

    @property
    def blade_profile_power_w(self) -> float:
        """P0 = (delta / 8) rho s A Omega^3 R^3 (W)."""
        return (self.profile_drag_coefficient / 8.0 * self.air_density_kg_m3
                * self.rotor_solidity * self.rotor_disc_area_m2
                * self.blade_angular_velocity_rad_s ** 3 * self.rotor_radius_m ** 3)

    @property
    def induced_power_w(self) -> float:
        """Pi = (1 + k) W^1.5 / sqrt(2 rho A): the induced power in hover (W)."""
        return ((1.0 + self.induced_power_correction) * math.pow(self.weight_n, 1.5)
                / math.sqrt(2.0 * self.air_density_kg_m3 * self.rotor_disc_area_m2))

    @property
    def hover_induced_velocity_mps(self) -> float:
        """v0 = sqrt(W / (2 rho A)): the mean rotor induced velocity in hover (m/s)."""
        return math.sqrt(self.weight_n / (2.0 * self.air_density_kg_m3
                                          * self.rotor_disc_area_m2))

    def power_w(self, speed_mps: float) -> float:
        """The propulsion power P(V) (W) in straight level flight at speed V (m/s), V >= 0.

        Parameters
        ----------
        speed_mps : float
            The speed V (m/s).

        Returns
        -------
        float
            P(V) in W; at V = 0 the hover power P0 + Pi.
        """
        v = float(speed_mps)
        if not v >= 0:
            raise ValueError(f"speed_mps = {speed_mps!r}: must be >= 0")
        p0, pi, v0 = (self.blade_profile_power_w, self.induced_power_w,
                      self.hover_induced_velocity_mps)
        blade = p0 * (1.0 + 3.0 * v * v / self.tip_speed_mps ** 2)
        ratio = v * v / (2.0 * v0 * v0)  # V^2 / (2 v0^2); V^4 / (4 v0^4) is its square
        induced = pi * math.sqrt(math.sqrt(1.0 + ratio * ratio) - ratio)
        parasite = (0.5 * self.fuselage_drag_ratio * self.air_density_kg_m3
                    * self.rotor_solidity * self.rotor_disc_area_m2 * v ** 3)
        return blade + induced + parasite

    @property
    def hover_power_w(self) -> float:
        """P(0) = P0 + Pi (W)."""
        return self.power_w(0.0)


DEFAULT_ROTARY_WING = RotaryWing()
"""The published parameters (Zeng, Xu, Zhang, Table I)."""


def budget_steps(budget: float, cost_per_step: float) -> int:
    """The steps a budget pays for: floor(budget / cost_per_step + 1e-9).

    Parameters
    ----------
    budget : float
        The budget: a flight time E (s) or an energy E (J).
    cost_per_step : float
        What one step costs, in the budget's unit: the slot T (s) or the energy P(V) T (J).

    Returns
    -------
    int
        The number of whole steps.
    """
    return math.floor(budget / cost_per_step + STEP_TOLERANCE)


__all__ = ["DEFAULT_ROTARY_WING", "ENERGY_MODELS", "STEP_TOLERANCE", "RotaryWing", "budget_steps"]
