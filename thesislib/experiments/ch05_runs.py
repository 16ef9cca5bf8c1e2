"""The run functions of Chapter 5: one controller in one building for a simulated period
(the unit of the sweeps), and the system-identification curve.

They live apart from :mod:`.ch05` (grid, tables, verdicts) because a cached run's key
follows the source of its module: editing how a table is drawn must not rerun a year of
EnergyPlus.

Metrics (Chapter 5, "Results"): cumulative emissions (tCO2), the daily mean building
temperature and the share of days it leaves [19, 24] C, per-step HVAC power, total and
daily reward, and the controller's latency per action.

Controllers: the sanity baselines ``constant`` (every action held at one level; at
mid-range, 0 in [-1, 1], unless ``constant_setpoint`` / ``constant_flow`` /
``constant_other`` say otherwise: the non-learning frontier sweeps them),
``random`` (uniform in [-1, 1], seeded) and ``blind_planner`` (PEARL's MPPI search driven
by scores that ignore the candidates), ``rbc`` (Appendix C), ``sac``, ``ppo`` and ``oracle`` (stable-baselines3,
:mod:`thesislib.agents.model_free`), ``pearl`` and the agent-decomposition variants of
Table "agent decomposition" — {deterministic, probabilistic} network x {random shooting,
MPPI} planner — where ``mpc_dnn`` is deterministic + random shooting (Ding et al.).
Deterministic variants commission with the random walk (a single network has no
variance to maximise), and so does every cell of the decomposition (``pearl_rw`` is
PEARL commissioned that way), so that its network axis compares networks only.

:func:`system_id_curve` is the system-identification experiment (Figure "system ID"):
the model's planning error on held-out days after 0-72 hours of commissioning with
max-variance exploration or a random walk.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from ..agents.baselines import rbc_action
from ..envs.buildings.interface import CONTROL_STEP_MINUTES, STEPS_PER_DAY, STEPS_PER_HOUR
from ..agents.model_free import PPOConfig, SACConfig
from ..agents.pearl import PEARLConfig
from ..results import RunContext
from ..utils import seed_everything

#: model-based variants: PEARLConfig overrides
VARIANTS = {
    "pearl": {"probabilistic": True, "planner": "mppi", "system_id": "max_variance"},
    "mpc_dnn": {"probabilistic": False, "planner": "random_shooting", "system_id": "random_walk"},
    "det_mppi": {"probabilistic": False, "planner": "mppi", "system_id": "random_walk"},
    "prob_rs": {"probabilistic": True, "planner": "random_shooting", "system_id": "random_walk"},
    "pearl_rw": {"probabilistic": True, "planner": "mppi", "system_id": "random_walk"},
}
#: the agent-decomposition cells (Table "agent decomposition"), all commissioned by the random walk
DECOMPOSITION = ("mpc_dnn", "det_mppi", "prob_rs", "pearl_rw")
MODEL_FREE = ("sac", "ppo", "oracle")
#: sanity baselines: no learning, no model
SANITY = ("constant", "random", "blind_planner")
CONTROLLERS = ("rbc", *SANITY, *VARIANTS, *MODEL_FREE)
#: RBC and model-based runs checkpoint every this many simulated days (a year of PEARL is
#: hours of CPU); a resumed run replays the stored actions in EnergyPlus, then continues
CHECKPOINT_DAYS = 7

#: Table "SAC Oracle hyperparameters" (Appendix C); the OfficeMedium uses the Mixed-Use column
ORACLE_SAC = {
    "mixed_use": SACConfig(batch_size=256, lr=3e-4, epochs=1, discount=0.9864, polyak=0.07815, reward_scale=2.0),
    "offices": SACConfig(batch_size=256, lr=1.5e-3, epochs=1, discount=0.7539, polyak=0.2532, reward_scale=20.0),
    "seminar_centre": SACConfig(batch_size=1024, lr=8e-3, epochs=1, discount=0.8533, polyak=0.2890,
                                reward_scale=20.0),
}


def oracle_config(building: str) -> SACConfig:
    """The Oracle's tuned SAC hyperparameters for ``building`` (the Mixed-Use column for the
    OfficeMedium)."""
    return ORACLE_SAC.get(building, ORACLE_SAC["mixed_use"])


@dataclass(frozen=True)
class BuildingRunConfig:
    """One :func:`run_building`: a controller in a building for a simulated period."""

    controller: str = "rbc"
    """One of :data:`CONTROLLERS`."""
    building: str = "office_mediterranean"
    """A name of :data:`thesislib.envs.buildings.BUILDING_NAMES`."""
    days: int = 14
    """Simulated days, from ``start``."""
    start: tuple[int, int] = (1, 1)
    """(day, month) the period starts."""
    seed: int = 0
    """Seeds Python, numpy, torch, the controller and the building."""
    pearl: PEARLConfig = field(default_factory=PEARLConfig)
    """PEARL's hyperparameters (the model-based variants override those of :data:`VARIANTS`)."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO's hyperparameters."""
    sac: SACConfig = field(default_factory=SACConfig)
    """SAC's hyperparameters (the Oracle uses :func:`oracle_config` instead)."""
    oracle_periods: int = 10
    """Passes over the building's period the Oracle is pre-trained for (thesis: 10 years)."""
    constant_setpoint: float = 0.0
    """The ``constant`` controller's action on every thermostat, in [-1, 1] (0: mid-range,
    21 C on the 16-26 C thermostats); the non-learning frontier sweeps it."""
    constant_flow: float = 0.0
    """The ``constant`` controller's action on the air handlers' flow rates (Mixed-Use),
    in [-1, 1] (-1: no flow, 1: full flow)."""
    constant_other: float = 0.0
    """The ``constant`` controller's action on every other control (Mixed-Use's AHU supply
    temperatures, 10-30 C), in [-1, 1]."""
    rbc_flow: float | None = None
    """The AHU flow rate (a fraction of its [0, 1] range; Mixed-Use) the RBC holds. None:
    Energym's default 1, the Appendix C RBC; 0.5 is the sensitivity row."""
    device: str = "cpu"
    """Torch device of the learning controllers (PEARL's ensemble and planner, sb3's
    networks): "cpu" or "cuda" (the notebook resolves ``--device`` with
    :func:`thesislib.utils.select_device`). Part of the run's key: a number computed on
    another device is another number."""


def _building(name: str, days: int, start, seed: int, ctx: RunContext | None, tag: str = "eplus"):
    from ..envs.buildings import make_building

    return make_building(name, days=days, start=start, seed=seed,
                         workdir=None if ctx is None else ctx.dir / tag)


def _agent(variant: dict, building, pearl: PEARLConfig, seed: int, device: str = "cpu"):
    from ..envs.buildings.reward import torch_reward
    from ..agents.pearl import PEARL
    from ..utils import run_device

    cfg = dataclasses.replace(pearl, **variant)
    low, high = building.obs_bounds
    return PEARL(building.obs_dim, building.action_dim, torch_reward(building.layout), cfg,
                 obs_low=low, obs_high=high, clock=building.layout["clock"],
                 step_minutes=CONTROL_STEP_MINUTES, seed=seed, device=run_device(device))


class RBC:
    """The Appendix C rule on each thermostat; the other controls (Mixed-Use's AHU flow
    rates and temperatures) held at Energym's defaults (flow 1, 20 C), which lie inside
    Energym's bounds (``building.default_setpoints``)."""

    def __init__(self, building, flow: float | None = None):
        self.b = building
        self.setpoints = np.where(building.thermostats, 22.0, building.default_setpoints).astype(float)
        if flow is not None:
            if not 0.0 <= flow <= 1.0:
                raise ValueError(f"the RBC's AHU flow must lie in [0, 1], not {flow}")
            self.setpoints[building.flows] = flow

    def act(self, info: dict) -> np.ndarray:
        b, th = self.b, self.b.thermostats
        T = b.thermostat_temperatures(info["zone_temperatures"])
        self.setpoints[th] = np.clip(rbc_action(self.setpoints[th], T), np.broadcast_to(b.lo, th.shape)[th],
                                     np.broadcast_to(b.hi, th.shape)[th])
        return np.clip(2 * (self.setpoints - b.lo) / (b.hi - b.lo) - 1, -1, 1)


class Sanity:
    """Sanity baselines: ``constant`` holds every action at one level (``constant``: the
    action vector; mid-range, 0 in [-1, 1], if None);
    ``random`` draws each action uniformly from [-1, 1] with a generator seeded by ``seed``;
    ``blind_planner`` is PEARL's own MPPI search (``pearl``'s horizon, candidates,
    iterations, elites, temperature, start mu^0 = 0 and spread) with every candidate
    scored by independent noise (:meth:`thesislib.agents.pearl.MPPIPlanner.blind`): it
    executes the planner's search noise around mid-range, so PEARL beats it only where its
    model's predictions steer the search."""

    def __init__(self, kind: str, action_dim: int, seed: int, pearl: PEARLConfig | None = None,
                 constant: np.ndarray | None = None):
        if kind not in SANITY:
            raise ValueError(f"unknown sanity baseline {kind!r}; choose from {SANITY}")
        self.kind, self.action_dim, self.rng = kind, action_dim, np.random.default_rng(seed)
        self.constant = np.zeros(action_dim, np.float32) if constant is None else np.asarray(constant, np.float32)
        if self.constant.shape != (action_dim,) or np.any(np.abs(self.constant) > 1):
            raise ValueError(f"a constant action must be {action_dim} values in [-1, 1], not {constant!r}")
        self.planner = None
        if kind == "blind_planner":
            from ..agents.pearl import MPPIPlanner, planner_config

            self.planner = MPPIPlanner(action_dim, planner_config(pearl or PEARLConfig(), CONTROL_STEP_MINUTES),
                                       seed=seed)

    def act(self, info: dict) -> np.ndarray:
        if self.kind == "constant":
            return self.constant.copy()
        if self.kind == "blind_planner":
            return self.planner.blind().astype(np.float32)
        return self.rng.uniform(-1, 1, self.action_dim).astype(np.float32)

    def state(self):
        """What a checkpoint needs to continue the same draws."""
        return self.planner.gen.get_state() if self.planner is not None else self.rng.bit_generator.state

    def load(self, state) -> None:
        if self.planner is not None:
            self.planner.gen.set_state(state.cpu())
        else:
            self.rng.bit_generator.state = state


def run_building(cfg: BuildingRunConfig, ctx: RunContext | None = None) -> dict:
    import torch

    if cfg.controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {cfg.controller!r}; choose from {CONTROLLERS}")
    for name in ("constant_setpoint", "constant_flow", "constant_other"):
        if not -1.0 <= getattr(cfg, name) <= 1.0:
            raise ValueError(f"BuildingRunConfig.{name} is an action in [-1, 1], not {getattr(cfg, name)}")
    seed_everything(cfg.seed)
    torch.set_num_threads(1)
    if cfg.controller in MODEL_FREE:
        return _run_model_free(cfg, ctx)
    with _building(cfg.building, cfg.days, cfg.start, cfg.seed, ctx) as building:  # closed however it ends
        return _run_model_based(cfg, ctx, building)


def _run_model_based(cfg: BuildingRunConfig, ctx: RunContext | None, building) -> dict:
    obs, info = building.reset()
    agent = rbc = None
    if cfg.controller == "rbc":
        rbc = RBC(building, cfg.rbc_flow)
    elif cfg.controller in SANITY:
        rbc = Sanity(cfg.controller, building.action_dim, cfg.seed, cfg.pearl,
                     constant=constant_action(building, cfg.constant_setpoint, cfg.constant_flow,
                                              cfg.constant_other))
    else:
        agent = _agent(VARIANTS[cfg.controller], building, cfg.pearl, cfg.seed, cfg.device)
    infos, latency, actions = [], [], []
    resumed = ctx.resume() if ctx is not None else None
    if resumed is not None:
        obs, info, infos, latency, actions = _replay(building, resumed[0], cfg)
        if agent is not None:
            agent.load_state_dict(resumed[0]["agent"])
        elif isinstance(rbc, RBC):
            rbc.setpoints = resumed[0]["rbc"].copy()
        else:
            rbc.load(resumed[0]["rbc"])
    done = False
    per_day = STEPS_PER_DAY
    while not done:
        start = time.perf_counter()
        action = rbc.act(info) if agent is None else agent.act(obs)
        latency.append(time.perf_counter() - start)
        next_obs, r, term, trunc, info = building.step(action)
        if agent is not None:
            agent.observe(obs, action, next_obs)
        obs, done = next_obs, term or trunc
        infos.append(_record(info, r))
        actions.append(np.asarray(action, np.float32))
        if ctx is not None:
            ctx.check_finite(r, "reward", len(infos))
            if not done and len(infos) % (CHECKPOINT_DAYS * per_day) == 0:
                ctx.checkpoint({"actions": np.array(actions), "infos": infos, "latency": latency,
                                "agent": agent.state_dict() if agent is not None else None,
                                "rbc": None if rbc is None else rbc.setpoints.copy() if isinstance(rbc, RBC)
                                else rbc.state()}, len(infos))
    evaluation = slice(commissioning_steps(cfg), None)
    return _metrics(infos, cfg) | {"latency_s": float(np.mean(latency[evaluation]))}


def constant_action(building, setpoint: float, flow: float, other: float) -> np.ndarray:
    """The constant controller's action: ``setpoint`` on every thermostat, ``flow`` on every
    air-handler flow rate, ``other`` on every other control (each in [-1, 1])."""
    return np.where(building.thermostats, setpoint, np.where(building.flows, flow, other)).astype(np.float32)


def _replay(building, state: dict, cfg: BuildingRunConfig):
    """Resume: EnergyPlus cannot restore a simulation's state, but it is deterministic, so
    the checkpointed actions are replayed (hundreds of steps per second) and each replayed
    reward is checked against the stored one before the controller takes over."""
    obs = info = None
    for k, (action, stored) in enumerate(zip(state["actions"], state["infos"])):
        obs, r, _, _, info = building.step(action)
        if not np.isclose(r, stored["reward"], rtol=1e-6, atol=1e-9):
            raise RuntimeError(f"{cfg.controller} in {cfg.building}: the EnergyPlus replay diverged from the "
                               f"checkpoint at step {k} (reward {r} vs {stored['reward']}); delete the run's "
                               "checkpoint to start afresh")
    return obs, info, list(state["infos"]), list(state["latency"]), list(state["actions"])


def _record(info: dict, reward: float) -> dict:
    """What the metrics need from one step (kept small: it is checkpointed); the zone
    temperatures are the comfort zones' (:mod:`thesislib.envs.buildings.interface`)."""
    return {"comfort_temperatures": np.asarray(info["comfort_temperatures"]), "energy_kwh": info["energy_kwh"],
            "gas_kwh": info.get("gas_kwh", 0.0), "emissions_g": info["emissions_g"],
            "comfort_term": info["comfort_term"], "carbon": info["carbon"], "reward": reward}


def commissioning_steps(cfg: BuildingRunConfig) -> int:
    """Control steps of PEARL's commissioning: left out of every controller's metrics."""
    return cfg.pearl.system_id_minutes // CONTROL_STEP_MINUTES


def _metrics(infos: list[dict], cfg: BuildingRunConfig) -> dict:
    """Chapter 5's metrics from each step's ``info``; every controller is scored on the
    same period, after PEARL's commissioning."""
    from ..envs.buildings.reward import T_HIGH, T_LOW

    per_day = STEPS_PER_DAY
    temps = np.array([float(np.mean(i["comfort_temperatures"])) for i in infos])  # building mean, comfort zones
    energy = np.array([i["energy_kwh"] + i.get("gas_kwh", 0.0) for i in infos])
    emissions = np.array([i["emissions_g"] for i in infos])
    rewards = np.array([i["reward"] for i in infos])
    comfort = np.array([i["comfort_term"] for i in infos])
    if not np.all(np.isfinite(rewards)):
        raise FloatingPointError(f"{cfg.controller} in {cfg.building}: non-finite reward")
    daily_T = temps.reshape(-1, per_day).mean(1)
    first = commissioning_steps(cfg)
    evaluation = slice(first, None)
    T_eval = temps[evaluation]
    # every metric covers the same steps, after commissioning: a day's mean is over its
    # evaluated steps (the first day's over those after the commissioning hours)
    day = np.arange(first, len(temps)) // per_day - first // per_day  # 0 = the first evaluated day
    daily_T_eval = np.bincount(day, weights=T_eval) / np.bincount(day)
    return {
        "emissions_t": float(emissions[evaluation].sum() / 1e6),
        "cumulative_emissions_t": (np.cumsum(emissions) / 1e6)[per_day - 1::per_day].tolist(),
        "daily_mean_temperature": daily_T.tolist(),
        "infraction_days_pct": float(100 * np.mean((daily_T_eval < T_LOW) | (daily_T_eval > T_HIGH))),
        "infraction_steps_pct": float(100 * np.mean((T_eval < T_LOW) | (T_eval > T_HIGH))),
        "reward": float(rewards[evaluation].sum()),
        # the reward's temperature term, as a penalty (>= 0): the frontier's comfort axis
        "comfort_penalty": float(-comfort[evaluation].sum()),
        "daily_reward": rewards.reshape(-1, per_day).sum(1).tolist(),
        "power_kw": (energy * STEPS_PER_HOUR).tolist(),
        # grid electricity alone (kW) and the grid's intensity (gCO2/kWh) per step: load shifting
        "grid_kw": (np.array([i["energy_kwh"] for i in infos]) * STEPS_PER_HOUR).tolist(),
        "carbon_g_per_kwh": [float(i["carbon"]) for i in infos],
        "steps": len(rewards),
    }


def _run_model_free(cfg: BuildingRunConfig, ctx: RunContext | None) -> dict:
    from ..agents.model_free import run_online, run_oracle

    steps = cfg.days * STEPS_PER_DAY
    with _building(cfg.building, cfg.days, cfg.start, cfg.seed, ctx) as building:
        extra = {}
        if cfg.controller == "oracle":
            infos, latency, curve = run_oracle(building, steps=steps, periods=cfg.oracle_periods, seed=cfg.seed,
                                               sac=oracle_config(cfg.building), device=cfg.device, ctx=ctx)
            extra["pretrain_rewards"] = curve  # whole-period sums, as sum(daily_reward)
        else:
            infos, latency = run_online(cfg.controller, building, steps=steps, steps_per_day=STEPS_PER_DAY,
                                        seed=cfg.seed, ppo=cfg.ppo, sac=cfg.sac, device=cfg.device)
    if len(infos) != steps:
        raise RuntimeError(f"{cfg.controller} logged {len(infos)} of {steps} steps")
    return _metrics(infos, cfg) | {"latency_s": latency} | extra


# ========================================================================== system ID
@dataclass(frozen=True)
class SystemIDConfig:
    """One :func:`system_id_curve`: commissioning with one strategy, then a held-out RBC day."""

    building: str = "office_mediterranean"
    """A name of :data:`thesislib.envs.buildings.BUILDING_NAMES`."""
    strategy: str = "max_variance"
    """"max_variance" (PEARL) or "random_walk"."""
    hours: tuple[int, ...] = (0, 3, 6, 12, 24, 48, 72)
    """Commissioning durations at which the model is evaluated."""
    holdout_days: int = 1
    """Days the RBC runs after commissioning: the held-out trajectory."""
    start: tuple[int, int] = (1, 1)
    """(day, month) the commissioning starts."""
    refit_every: int = 1
    """Model updates every this many commissioning steps (1: after every step, as PEARL)."""
    seed: int = 0
    """Seeds the agent, the building and every generator of the run."""
    pearl: PEARLConfig = field(default_factory=PEARLConfig)
    """PEARL's hyperparameters (``system_id_minutes`` is set from ``hours``)."""
    device: str = "cpu"
    """Torch device of PEARL's ensemble and planner (see :attr:`BuildingRunConfig.device`)."""


def system_id_curve(cfg: SystemIDConfig, ctx: RunContext | None = None) -> dict:
    """Commission for ``max(hours)`` hours with ``strategy`` (model refit as in PEARL's
    commissioning), keeping a copy of the model at each duration; then run the RBC for
    ``holdout_days`` and report each copy's planning error (mean absolute error of the
    comfort zones' temperature over PEARL's planning horizon, open loop under the RBC's
    actions), the same at one step (10 minutes), and the errors of predicting "no change"
    from the same starts over both horizons."""
    import torch

    if cfg.strategy not in ("max_variance", "random_walk"):
        raise ValueError(f"unknown system-ID strategy {cfg.strategy!r}")
    seed_everything(cfg.seed)
    torch.set_num_threads(1)
    steps = max(cfg.hours) * STEPS_PER_HOUR
    days = -(-(steps + cfg.holdout_days * STEPS_PER_DAY) // STEPS_PER_DAY)
    with _building(cfg.building, days, cfg.start, cfg.seed, ctx, tag="eplus-sysid") as building:
        return _system_id(cfg, building, steps)


def rbc_holdout(building, obs, info, dtype=None) -> tuple[np.ndarray, np.ndarray]:
    """Run the RBC from (``obs``, ``info``) to the end of the building's period: the
    held-out trajectory as (observations, one more than the actions; actions)."""
    rbc = RBC(building)
    hold_obs, hold_act, done = [obs], [], False
    while not done:
        a = rbc.act(info)
        obs, _, term, trunc, info = building.step(a)
        hold_obs.append(obs)
        hold_act.append(a)
        done = term or trunc
    return np.array(hold_obs, dtype), np.array(hold_act, dtype)


def _system_id(cfg: SystemIDConfig, building, steps: int) -> dict:
    pearl = dataclasses.replace(cfg.pearl, system_id_minutes=max(1, steps) * CONTROL_STEP_MINUTES)
    agent = _agent(VARIANTS["pearl"] | {"system_id": cfg.strategy}, building, pearl, cfg.seed, cfg.device)
    obs, info = building.reset()
    snapshots, snapshot_steps = {}, {h * STEPS_PER_HOUR for h in cfg.hours}
    for t in range(steps + 1):
        if t in snapshot_steps:
            if t % cfg.refit_every:  # the model has not seen the latest transitions yet
                agent.fit()
            snapshots[t // STEPS_PER_HOUR] = copy.deepcopy(agent.model.state_dict())
        if t == steps:
            break
        action = agent.act(obs)
        next_obs, *_, info = building.step(action)
        agent.observe(obs, action, next_obs, refit=(t + 1) % cfg.refit_every == 0)
        obs = next_obs
    hold_obs, hold_act = rbc_holdout(building, obs, info)
    from ..agents.pearl import persistence_error

    horizon, dims = agent.planner.cfg.horizon, building.layout["zone_temperatures"]
    errors, one_step = {}, {}
    for h, state in snapshots.items():
        agent.model.load_state_dict(state)
        # each snapshot's particle noise from its own generator, seeded by (run seed, hours)
        errors[h] = agent.open_loop_error(hold_obs, hold_act, horizon=horizon, dims=dims, seed=10_000 * cfg.seed + h)
        one_step[h] = agent.open_loop_error(hold_obs, hold_act, horizon=1, dims=dims, seed=10_000 * cfg.seed + h)
    history = cfg.pearl.history
    return {"hours": list(errors), "planning_error_c": list(errors.values()),
            "no_change_error_c": persistence_error(hold_obs, horizon=horizon, dims=dims, history=history),
            "one_step_error_c": list(one_step.values()),
            "no_change_one_step_c": persistence_error(hold_obs, horizon=1, dims=dims, history=history),
            "horizon_steps": horizon, "holdout_steps": len(hold_act)}
