"""The Chapter 5 reward (Appendix A, "Reward Function").

R = E + Temp with the emissions term E = -phi * energy * carbon and, summed over zones,
Temp^i = 0 inside [T_low, T_high] and -min((T_low - T^i)^2, (T_high - T^i)^2) outside.

The thesis's buildings are all-electric as far as its reward is concerned; buildings that
also burn natural gas (the AHU heating coils of Sinergym's OfficeMedium, the Seminar
Centre's backup boiler) would get free heat from a reward that only counts electricity,
so the emissions term here adds ``gas * GAS_G_PER_KWH`` (a constant combustion factor) to
``energy * carbon``. With no gas the term is exactly the thesis's.
"""

from __future__ import annotations

import numpy as np

PHI = 0.001
T_LOW, T_HIGH = 19.0, 24.0
#: gCO2 per kWh of natural gas burnt (IPCC 2006 default, 56.1 tCO2/TJ)
GAS_G_PER_KWH = 202.0


def temperature_term(zone_temperatures, low: float = T_LOW, high: float = T_HIGH) -> np.ndarray:
    """Summed comfort penalty over the last axis (zones)."""
    T = np.asarray(zone_temperatures, float)
    outside = (T < low) | (T > high)
    pen = np.minimum((low - T) ** 2, (high - T) ** 2)
    return -(outside * pen).sum(-1)


def emissions_g(energy, carbon, gas=0.0) -> np.ndarray:
    """gCO2 of one step: electricity (kWh) at the grid's intensity plus gas (kWh) burnt."""
    return np.asarray(energy, float) * np.asarray(carbon, float) + GAS_G_PER_KWH * np.asarray(gas, float)


def emissions_term(energy, carbon, phi: float = PHI, gas=0.0) -> np.ndarray:
    return -phi * emissions_g(energy, carbon, gas)


def reward(energy, carbon, zone_temperatures, *, gas=0.0, phi: float = PHI, low: float = T_LOW,
           high: float = T_HIGH) -> np.ndarray:
    return emissions_term(energy, carbon, phi, gas) + temperature_term(zone_temperatures, low, high)


def torch_reward(layout: dict, *, phi: float = PHI, low: float = T_LOW, high: float = T_HIGH):
    """The same reward on batches of (predicted) observations, for planners:
    ``reward_fn(obs, action)`` with ``obs[..., layout[...]]`` holding the inputs."""
    import torch

    def reward_fn(obs, action):
        T = obs[..., layout["zone_temperatures"]]
        pen = torch.minimum((low - T) ** 2, (high - T) ** 2) * ((T < low) | (T > high))
        grams = obs[..., layout["energy_kwh"]].clamp_min(0) * obs[..., layout["carbon"]]
        if "gas_kwh" in layout:
            grams = grams + GAS_G_PER_KWH * obs[..., layout["gas_kwh"]].clamp_min(0)
        return -phi * grams - pen.sum(-1)

    return reward_fn
