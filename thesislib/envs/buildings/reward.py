"""The Chapter 5 reward (Appendix A, "Reward Function").

R = E + Temp with the emissions term E = -phi * energy * carbon and, summed over zones,
Temp^i = 0 inside [T_low, T_high] and -min((T_low - T^i)^2, (T_high - T^i)^2) outside.
"""

from __future__ import annotations

import numpy as np

PHI = 0.001
T_LOW, T_HIGH = 19.0, 24.0


def temperature_term(zone_temperatures, low: float = T_LOW, high: float = T_HIGH) -> np.ndarray:
    """Summed comfort penalty over the last axis (zones)."""
    T = np.asarray(zone_temperatures, float)
    outside = (T < low) | (T > high)
    pen = np.minimum((low - T) ** 2, (high - T) ** 2)
    return -(outside * pen).sum(-1)


def emissions_term(energy, carbon, phi: float = PHI) -> np.ndarray:
    return -phi * np.asarray(energy, float) * np.asarray(carbon, float)


def reward(energy, carbon, zone_temperatures, *, phi: float = PHI, low: float = T_LOW,
           high: float = T_HIGH) -> np.ndarray:
    return emissions_term(energy, carbon, phi) + temperature_term(zone_temperatures, low, high)


def torch_reward(layout: dict, *, phi: float = PHI, low: float = T_LOW, high: float = T_HIGH):
    """The same reward on batches of (predicted) observations, for planners:
    ``reward_fn(obs, action)`` with ``obs[..., layout[...]]`` holding the inputs."""
    import torch

    def reward_fn(obs, action):
        T = obs[..., layout["zone_temperatures"]]
        pen = torch.minimum((low - T) ** 2, (high - T) ** 2) * ((T < low) | (T > high))
        energy = obs[..., layout["energy_kwh"]].clamp_min(0)
        return -phi * energy * obs[..., layout["carbon"]] - pen.sum(-1)

    return reward_fn
