"""Rule-based control and random-walk system identification (Appendix C)."""

from __future__ import annotations

import numpy as np

RBC_SETPOINT = 22.0
RBC_DEADBAND = 0.8  # no change while the zone is within +-0.8 C of 22 C
RBC_STEP = 0.5


def rbc_action(setpoints: np.ndarray, zone_temperatures: np.ndarray) -> np.ndarray:
    """Eq. "rbc policy": nudge each zone's setpoint by +-0.5 C when its temperature leaves
    [21.2, 22.8] C, otherwise keep it."""
    sp, T = np.asarray(setpoints, float), np.asarray(zone_temperatures, float)
    if sp.shape != T.shape:
        raise ValueError(f"{sp.shape[0] if sp.ndim else 1} setpoints for {T.shape} zone temperatures")
    step = np.where(T <= RBC_SETPOINT - RBC_DEADBAND, RBC_STEP, np.where(T >= RBC_SETPOINT + RBC_DEADBAND,
                                                                         -RBC_STEP, 0.0))
    return sp + step


def random_walk(a: np.ndarray, low: np.ndarray, high: np.ndarray, delta: np.ndarray,
                rng: np.random.Generator) -> np.ndarray:
    """Eq. "system ID" (Lazic et al.): a[t+1] = clip(a[t] + v, a_min, a_max), v ~ U(-delta, delta)."""
    a = np.asarray(a, float)
    return np.clip(a + rng.uniform(-delta, delta, a.shape), low, high)
