"""The interface every Chapter 5 building shares: action scaling, observation layout and
the per-step reward and metrics (Appendix A).

Observation (``n`` comfort zones): zone air temperatures (n), zone relative humidities
(n), outdoor temperature, humidity and direct solar radiation, sin/cos of the hour and
of the day of year, grid carbon intensity, and the last step's electricity and natural
gas in kWh — what a model needs to predict the reward.

Comfort is scored (reward and infraction metric) over each building's *comfort zones*:
the zones a thermostat control is named after (Energym's controlled-zone temperature
outputs; for Mixed-Use Z02-Z05 and Z08-Z11, not the four zones that only share a
thermostat or have none). Every zone's temperature stays in the observation.

Every observation has fixed physical bounds (:func:`obs_bounds`, Energym's variable
bounds where Energym states them): model-based controllers normalise with them (SPEC,
"Normalisation in the reference code"), never with statistics of the data collected
so far. The four calendar features are sin/cos pairs that advance by a known angle per
step (``layout()["clock"]``), so a planner can advance them analytically.
"""

from __future__ import annotations

import numpy as np

from .reward import emissions_g, emissions_term, temperature_term

#: The control step of every Chapter 5 building: a controller acts every 10 minutes
#: (Chapter 5, "Experimental setup"). The only place it is set; everything else derives.
CONTROL_STEP_MINUTES = 10
STEPS_PER_HOUR = 60 // CONTROL_STEP_MINUTES
STEPS_PER_DAY = 24 * STEPS_PER_HOUR


def obs_dim(n_zones: int) -> int:
    return 2 * n_zones + 3 + 4 + 3


#: Energym's bounds of zone air temperature (Zxx_T), relative humidity (Zxx_RH, Ext_RH)
#: and direct solar irradiance (Ext_Irr, W/m2)
ZONE_T_BOUNDS, RH_BOUNDS, SOLAR_BOUNDS = (10.0, 40.0), (0.0, 100.0), (0.0, 1000.0)
#: grid carbon intensity, gCO2/kWh (the shipped GR and DK 2017 series peak at ~1080)
CARBON_BOUNDS = (0.0, 1200.0)


def layout(n_zones: int, comfort: list[int] | None = None, *,
           step_minutes: int = CONTROL_STEP_MINUTES) -> dict:
    """Where the reward's inputs sit in the observation (for model-based planners).

    ``zone_temperatures``: the comfort zones' temperature columns (all zones if
    ``comfort`` is None); ``all_zone_temperatures``: every zone's; ``clock``:
    ``(sin column, cos column, period in steps)`` of the hour-of-day and day-of-year
    features."""
    n = n_zones
    comfort = list(range(n)) if comfort is None else [int(i) for i in comfort]
    per_day = 24 * 60 // step_minutes
    return {"zone_temperatures": comfort, "all_zone_temperatures": slice(0, n),
            "clock": ((2 * n + 3, 2 * n + 4, per_day), (2 * n + 5, 2 * n + 6, 365 * per_day)),
            "carbon": 2 * n + 7, "energy_kwh": 2 * n + 8, "gas_kwh": 2 * n + 9}


def obs_bounds(n_zones: int, *, outdoor_t: tuple[float, float], peak_kw: float, gas_peak_kw: float,
               step_minutes: int = CONTROL_STEP_MINUTES) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of every observation: Energym's bounds for zone and weather variables,
    ``outdoor_t`` for the outdoor temperature (Energym's [-10, 40] C for Athens), [-1, 1]
    for the calendar features, :data:`CARBON_BOUNDS`, and ``[0, peak * step]`` kWh for
    the electricity and gas of one step."""
    n, h = n_zones, step_minutes / 60
    rows = ([ZONE_T_BOUNDS] * n + [RH_BOUNDS] * n + [outdoor_t, RH_BOUNDS, SOLAR_BOUNDS] + [(-1.0, 1.0)] * 4
            + [CARBON_BOUNDS, (0.0, peak_kw * h), (0.0, gas_peak_kw * h)])
    arr = np.array(rows, np.float32)
    return arr[:, 0].copy(), arr[:, 1].copy()


def comfort_zones(zones: list[str], thermostats: list[str]) -> list[int]:
    """Indices of the zones named like a thermostat control (``Z05_T_Thermostat_sp`` ->
    the zone numbered 5: ``TZ5``, ``TZ_05``): Energym's controlled-zone outputs."""
    import re

    number = lambda s: int(re.findall(r"\d+", s)[0])  # noqa: E731
    wanted = {number(t) for t in thermostats}
    found = [i for i, z in enumerate(zones) if re.search(r"\d+", z) and number(z) in wanted]
    if len(found) != len(wanted):
        raise ValueError(f"thermostats {thermostats} do not each name one of the zones {zones}")
    return found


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
    """One observation (the module docstring's layout). ``hour`` is the *fractional* hour of
    day, EnergyPlus's hour plus minutes / 60 in every building, so its sin/cos pair turns by
    exactly 2 pi / :data:`STEPS_PER_DAY` per control step (``layout()["clock"]``)."""
    return np.r_[temps, hums, t_out, rh_out, solar,
                 np.sin(2 * np.pi * hour / 24), np.cos(2 * np.pi * hour / 24),
                 np.sin(2 * np.pi * day_of_year / 365), np.cos(2 * np.pi * day_of_year / 365), carbon,
                 energy_kwh, gas_kwh].astype(np.float32)


def score(info: dict, phi: float, setpoints: np.ndarray, comfort_zones: list[int] | None = None
          ) -> tuple[float, dict]:
    """The Appendix A reward of one step and the step's metrics, added to ``info``; the
    comfort term sums over ``comfort_zones`` (all zones if None), whose temperatures are
    ``info["comfort_temperatures"]``."""
    T = np.asarray(info["zone_temperatures"])
    info["comfort_temperatures"] = T if comfort_zones is None else T[list(comfort_zones)]
    e = float(emissions_term(info["energy_kwh"], info["carbon"], phi, info["gas_kwh"]))
    comfort = float(temperature_term(info["comfort_temperatures"]))
    grams = float(emissions_g(info["energy_kwh"], info["carbon"], info["gas_kwh"]))
    info |= {"emissions_g": grams, "comfort_term": comfort, "emissions_term": e, "setpoints": setpoints}
    return e + comfort, info


def stack_history(recent: list[np.ndarray], history: int) -> np.ndarray:
    """The agent's input ``[o_t, o_{t-1}, ..., o_{t-h}]`` (Appendix C, "History" h) from the
    most recent observations, oldest first and ``recent[-1] = o_t``; before ``h`` steps have
    passed the oldest one is repeated. Shared by PEARL and the model-free baselines."""
    if not recent:
        raise ValueError("stack_history needs at least the current observation")
    past = list(recent[-(history + 1):])
    past = [past[0]] * (history + 1 - len(past)) + past
    return np.concatenate(past[::-1]).astype(np.float32)
