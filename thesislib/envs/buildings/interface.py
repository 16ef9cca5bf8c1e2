"""The interface every Chapter 5 building shares: action scaling, observation layout and
the per-step reward and metrics (Appendix A).

Observation (``n`` comfort zones): zone air temperatures (n), zone relative humidities
(n), outdoor temperature, humidity and direct solar radiation, sin/cos of the hour and
of the day of year, grid carbon intensity, and the last step's electricity and natural
gas in kWh — what a model needs to predict the reward.
"""

from __future__ import annotations

import numpy as np

from .reward import emissions_g, emissions_term, temperature_term


def obs_dim(n_zones: int) -> int:
    return 2 * n_zones + 3 + 4 + 3


def layout(n_zones: int) -> dict:
    """Where the reward's inputs sit in the observation (for model-based planners)."""
    n = n_zones
    return {"zone_temperatures": slice(0, n), "carbon": 2 * n + 7, "energy_kwh": 2 * n + 8, "gas_kwh": 2 * n + 9}


def scale_action(action, lo, hi, dim: int, expected: str) -> np.ndarray:
    """Setpoints ``lo + (a + 1) / 2 * (hi - lo)`` of an action in [-1, 1]^dim; ``expected``
    says what the building takes, for the error on a wrong shape."""
    action = np.asarray(action, float)
    if action.shape != (dim,):
        raise ValueError(f"action has shape {action.shape}; {expected}")
    if np.any(np.abs(action) > 1 + 1e-6) or not np.all(np.isfinite(action)):
        raise ValueError(f"actions must lie in [-1, 1]; got min {action.min():.3f}, max {action.max():.3f}")
    return lo + (action + 1) / 2 * (hi - lo)


def carbon_at(carbon: np.ndarray, day_of_year: int, hour: int) -> float:
    """The hourly carbon intensity at (day of year, hour), wrapping around the series."""
    return float(carbon[((day_of_year - 1) * 24 + hour) % len(carbon)])


def observation(temps, hums, t_out, rh_out, solar, hour: float, day_of_year: int, carbon: float,
                energy_kwh: float, gas_kwh: float) -> np.ndarray:
    return np.r_[temps, hums, t_out, rh_out, solar,
                 np.sin(2 * np.pi * hour / 24), np.cos(2 * np.pi * hour / 24),
                 np.sin(2 * np.pi * day_of_year / 365), np.cos(2 * np.pi * day_of_year / 365), carbon,
                 energy_kwh, gas_kwh].astype(np.float32)


def score(info: dict, phi: float, setpoints: np.ndarray) -> tuple[float, dict]:
    """The Appendix A reward of one step and the step's metrics, added to ``info``."""
    e = float(emissions_term(info["energy_kwh"], info["carbon"], phi, info["gas_kwh"]))
    comfort = float(temperature_term(info["zone_temperatures"]))
    grams = float(emissions_g(info["energy_kwh"], info["carbon"], info["gas_kwh"]))
    info |= {"emissions_g": grams, "comfort_term": comfort, "emissions_term": e, "setpoints": setpoints}
    return e + comfort, info
