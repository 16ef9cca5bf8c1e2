"""One controller in one building for a simulated period: the unit of the Chapter 5 sweeps.

Metrics (Chapter 5, "Results"): cumulative emissions (tCO2), the daily mean building
temperature and the share of days it leaves [19, 24] C, per-step HVAC power, total reward
and the controller's latency per action.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..presets import PEARLConfig
from ..results import RunContext
from ..utils import seed_everything
from .baselines import rbc_action

CONTROLLERS = ("rbc", "pearl")


@dataclass(frozen=True)
class BuildingRunConfig:
    controller: str = "rbc"
    climate: str = "mediterranean"
    days: int = 14
    start: tuple[int, int] = (1, 1)
    seed: int = 0
    pearl: PEARLConfig = field(default_factory=PEARLConfig)


def run_building(cfg: BuildingRunConfig, ctx: RunContext | None = None) -> dict:
    import torch

    from ..envs.buildings.office import STEPS_PER_HOUR, OfficeBuilding
    from ..envs.buildings.reward import T_HIGH, T_LOW, torch_reward
    from .pearl import PEARL

    if cfg.controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {cfg.controller!r}; choose from {CONTROLLERS}")
    seed_everything(cfg.seed)
    torch.set_num_threads(1)
    building = OfficeBuilding(cfg.climate, days=cfg.days, start=cfg.start, seed=cfg.seed,
                              workdir=None if ctx is None else ctx.dir / "eplus")
    obs, info = building.reset()
    lo, hi = building.lo, building.hi
    setpoints = np.full(building.action_dim, 22.0)
    agent = None
    if cfg.controller == "pearl":
        agent = PEARL(building.obs_dim, building.action_dim, torch_reward(building.layout), cfg.pearl,
                      step_minutes=60 // STEPS_PER_HOUR, seed=cfg.seed)
    temps, energy, emissions, rewards, latency = [], [], [], [], []
    done = False
    while not done:
        start = time.perf_counter()
        if agent is None:
            setpoints = np.clip(rbc_action(setpoints, info["zone_temperatures"]), lo, hi)
            action = 2 * (setpoints - lo) / (hi - lo) - 1
        else:
            action = agent.act(obs)
        latency.append(time.perf_counter() - start)
        next_obs, r, term, trunc, info = building.step(action)
        if agent is not None:
            agent.observe(obs, action, next_obs)
        obs, done = next_obs, term or trunc
        temps.append(float(info["zone_temperatures"].mean()))
        energy.append(info["energy_kwh"])
        emissions.append(info["emissions_g"])
        rewards.append(r)
        if ctx is not None:
            ctx.check_finite(r, "reward", len(rewards))
    building.close()
    per_day = 24 * STEPS_PER_HOUR
    daily_T = np.array(temps).reshape(-1, per_day).mean(1)
    # every controller is scored on the same period: after PEARL's commissioning
    evaluation = slice(cfg.pearl.system_id_minutes // (60 // STEPS_PER_HOUR), None)
    return {
        "emissions_t": float(np.sum(emissions[evaluation]) / 1e6),
        "cumulative_emissions_t": (np.cumsum(emissions) / 1e6)[per_day - 1::per_day].tolist(),
        "daily_mean_temperature": daily_T.tolist(),
        "infraction_days_pct": float(100 * np.mean((daily_T < T_LOW) | (daily_T > T_HIGH))),
        "infraction_steps_pct": float(100 * np.mean(
            (np.array(temps[evaluation]) < T_LOW) | (np.array(temps[evaluation]) > T_HIGH))),
        "reward": float(np.sum(rewards[evaluation])),
        "power_kw": (np.array(energy) * STEPS_PER_HOUR).tolist(),
        "latency_s": float(np.mean(latency[evaluation])),
        "steps": len(rewards),
    }
