"""The default building: real EnergyPlus 25.2 through Sinergym, 2-day simulations."""

import importlib.util

import numpy as np
import pytest

# the package's own modules are imported plainly: an ImportError in them is a failure
from thesislib.envs.buildings import interface, office
from thesislib.envs.buildings.reward import reward

# what may be missing is the optional third-party simulator stack (pip extra "buildings")
needs_sinergym = pytest.mark.skipif(importlib.util.find_spec("sinergym") is None,
                                    reason="the default building runs EnergyPlus through Sinergym "
                                           "(pip install 'thesislib[buildings]')")


def _run(b, action):
    obs, info = b.reset()
    temps, energy, rewards, infos, observations = [], [], [], [], [obs]
    done = False
    while not done:
        obs, r, term, trunc, info = b.step(action)
        done = term or trunc
        temps.append(info["zone_temperatures"].mean())
        energy.append(info["energy_kwh"])
        rewards.append(r)
        infos.append(info)
        observations.append(obs)
    return np.array(temps), np.array(energy), np.array(rewards), infos, np.array(observations)


@pytest.fixture(scope="module")
def summer_runs(tmp_path_factory):
    carbon = np.full(8760, 400.0)
    out = {}
    for name, level in (("cool", -0.5), ("warm", 0.5)):
        b = office.OfficeBuilding("mediterranean", days=2, start=(15, 7), carbon=carbon,
                                  workdir=tmp_path_factory.mktemp(name))
        out[name] = _run(b, np.full(b.action_dim, level))
        b.close()
    return out


@needs_sinergym
def test_two_days_run_with_plausible_values(summer_runs):
    temps, energy, rewards, infos, observations = summer_runs["cool"]
    assert len(temps) == 2 * 24 * 6, "10-minute steps"
    assert observations.shape == (2 * 24 * 6 + 1, 40) and np.all(np.isfinite(observations))
    # the hour-of-day pair turns by one 2 pi / 144 step every step (fractional hour, as in
    # Energym); Sinergym's last step repeats the previous observation (the simulation has ended)
    s_h, c_h, per_day = interface.layout(len(office.ZONES))["clock"][0]
    angle = np.unwrap(np.arctan2(observations[:, s_h], observations[:, c_h]))
    np.testing.assert_allclose(np.diff(angle)[:-1], 2 * np.pi / per_day, atol=1e-4)
    assert 15 < temps.min() and temps.max() < 35
    assert np.all(energy >= 0) and energy.sum() > 0
    assert all(i["gas_kwh"] >= 0 for i in infos)
    assert [i["day_of_year"] for i in infos[::144]] == [196, 197], "15 and 16 July"


@needs_sinergym
def test_setpoints_move_zone_temperatures(summer_runs):
    cool, warm = summer_runs["cool"], summer_runs["warm"]
    # setpoints 19 C vs 25 C (deadband 1 C): cooling to the lower setpoint costs more energy
    assert cool[0][-144:].mean() < warm[0][-144:].mean() - 3
    assert cool[1].sum() > warm[1].sum()


@needs_sinergym
def test_reward_is_the_thesis_formula(summer_runs):
    import torch

    from thesislib.envs.buildings.reward import torch_reward

    _, _, rewards, infos, _ = summer_runs["cool"]
    for r, info in zip(rewards[::37], infos[::37]):
        assert r == pytest.approx(float(reward(info["energy_kwh"], info["carbon"], info["zone_temperatures"],
                                               gas=info["gas_kwh"])))
    # the planner's batched version agrees on a hand-made observation
    layout = {"zone_temperatures": slice(0, 3), "carbon": 3, "energy_kwh": 4}
    obs = torch.tensor([[18.0, 21.0, 25.5, 500.0, 2000.0]])
    expect = reward(2000.0, 500.0, np.array([18.0, 21.0, 25.5]))
    assert float(torch_reward(layout)(obs, None)[0]) == pytest.approx(float(expect))
    # gas burnt counts at the constant combustion factor
    from thesislib.envs.buildings.reward import GAS_G_PER_KWH, PHI

    layout_gas = layout | {"gas_kwh": 5}
    obs_gas = torch.tensor([[18.0, 21.0, 25.5, 500.0, 2000.0, 100.0]])
    assert float(torch_reward(layout_gas)(obs_gas, None)[0]) == pytest.approx(float(expect) - PHI * 100 * GAS_G_PER_KWH)
    assert float(reward(0.0, 500.0, np.array([21.0]), gas=10.0)) == pytest.approx(-PHI * 10 * GAS_G_PER_KWH)


@needs_sinergym
def test_bad_inputs_raise_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown climate"):
        office.OfficeBuilding("tropical")
    with pytest.raises(ValueError, match="hourly series"):
        office.OfficeBuilding(carbon=np.ones(10))
    b = office.OfficeBuilding(days=1, workdir=tmp_path)
    b.reset()
    with pytest.raises(ValueError, match="one setpoint per conditioned zone"):
        b.step(np.zeros(3))
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        b.step(np.full(b.action_dim, 2.0))
    b.close()


def test_shipped_carbon_series():
    from thesislib.envs.buildings.carbon import at_control_steps, carbon_intensity

    gr, dk = carbon_intensity("GR"), carbon_intensity("DK")
    assert gr.shape == dk.shape == (8760,)
    # Greece 2017 is lignite-heavy, Denmark wind-heavy
    assert 600 < gr.mean() < 900 and 150 < dk.mean() < 450 and gr.mean() > 2 * dk.mean()
    assert gr.min() > 300, "no gaps left in the record"
    steps = at_control_steps(gr, 6)
    assert len(steps) == 6 * 8760 and np.all(steps[:6] == gr[0])
    with pytest.raises(ValueError, match="shipped"):
        carbon_intensity("FR")


@needs_sinergym
def test_default_carbon_follows_the_climate(tmp_path):
    b = office.OfficeBuilding("mediterranean", days=1, start=(10, 1), workdir=tmp_path)
    obs, info = b.reset()
    from thesislib.envs.buildings.carbon import carbon_intensity

    assert info["carbon"] == pytest.approx(carbon_intensity("GR")[9 * 24 + int(info["hour"])])
    assert obs[b.layout["carbon"]] == pytest.approx(info["carbon"], rel=1e-6)
    assert obs[b.layout["energy_kwh"]] == pytest.approx(info["energy_kwh"], rel=1e-5)
    b.close()


def test_comfort_zones_are_the_zones_named_after_a_thermostat():
    from thesislib.envs.buildings import interface

    zones = [f"TZ{k}" for k in range(1, 13)]
    thermostats = [f"Z{k:02d}_T_Thermostat_sp" for k in (8, 2, 3, 4, 11, 10, 9, 5)]
    assert [zones[i] for i in interface.comfort_zones(zones, thermostats)] == [
        "TZ2", "TZ3", "TZ4", "TZ5", "TZ8", "TZ9", "TZ10", "TZ11"]
    assert interface.comfort_zones(["TZ_01", "TZ_15"], ["Z15_T_Thermostat_sp", "Z01_T_Thermostat_sp"]) == [0, 1]
    with pytest.raises(ValueError, match="do not each name"):
        interface.comfort_zones(["TZ1"], ["Z02_T_Thermostat_sp"])
    lay = interface.layout(12, [1, 2])
    assert lay["zone_temperatures"] == [1, 2] and lay["all_zone_temperatures"] == slice(0, 12)
    (s_h, c_h, per_day), (s_d, c_d, per_year) = lay["clock"]
    assert (s_h, c_h, s_d, c_d, per_day, per_year) == (27, 28, 29, 30, 144, 365 * 144)


def test_observation_bounds_follow_energym_and_hold_the_energy_of_a_peak_step():
    from thesislib.envs.buildings import interface

    low, high = interface.obs_bounds(2, outdoor_t=(-10.0, 40.0), peak_kw=60.0, gas_peak_kw=30.0)
    assert low.shape == high.shape == (interface.obs_dim(2),) and np.all(high > low)
    np.testing.assert_allclose(low[:2], 10.0), np.testing.assert_allclose(high[:2], 40.0)  # Energym's Zxx_T
    lay = interface.layout(2)
    assert high[lay["energy_kwh"]] == pytest.approx(10.0) and high[lay["gas_kwh"]] == pytest.approx(5.0)
    assert (low[4], high[4]) == (-10.0, 40.0) and high[6] == 1000.0  # outdoor T, solar (Ext_Irr)


def test_sanity_baselines():
    from thesislib.experiments.ch05_runs import Sanity

    assert np.all(Sanity("constant", 5, 0).act({}) == 0), "mid-range"
    draws = np.array([Sanity("random", 5, 3).act({}) for _ in range(2)])
    assert np.all(np.abs(draws) <= 1) and np.array_equal(draws[0], draws[1]), "seeded"
    r = Sanity("random", 5, 3)
    assert not np.array_equal(r.act({}), r.act({}))
    with pytest.raises(ValueError, match="unknown sanity"):
        Sanity("zero", 5, 0)


def test_blind_planner_executes_pearls_search_noise_and_resumes():
    """The "Blind planner" baseline: PEARL's MPPI search scored by noise, so its actions
    are mid-range plus the search's noise (smaller than the start spread sigma^0 = 0.25,
    since it averages elites), seeded, state-independent, and a checkpointed generator
    continues the same draws."""
    from thesislib.experiments.ch05_runs import Sanity

    b = Sanity("blind_planner", 5, 0)
    A = np.array([b.act({}) for _ in range(200)])
    assert np.all(np.abs(A) <= 1) and abs(A.mean()) < 0.05, "centred on mid-range"
    assert 0.05 < A.std() < 0.25, f"the search noise, not a constant nor sigma^0: std {A.std():.3f}"
    again = Sanity("blind_planner", 5, 0)
    assert np.array_equal(again.act({"zone_temperatures": np.ones(3)}), A[0]), "seeded, ignores what it sees"
    c = Sanity("blind_planner", 5, 1)
    c.act({})
    saved = c.state()
    nxt = c.act({})
    d = Sanity("blind_planner", 5, 7)
    d.load(saved)
    assert np.array_equal(d.act({}), nxt), "resumes from the checkpointed generator"


def test_office_hour_feature_is_fractional():
    """The hour-of-day feature is EnergyPlus's hour plus minutes / 60, as in the Energym
    buildings (checked on a raw Sinergym observation, no simulation needed)."""
    b = office.OfficeBuilding.__new__(office.OfficeBuilding)
    b.carbon = np.arange(8760.0)
    b.names = ([f"T_{z}" for z in office.ZONES] + [f"RH_{z}" for z in office.ZONES]
               + ["T_out", "RH_out", "solar", "month", "day_of_month", "hour", "minutes", "day_of_year",
                  "hvac_electricity", "gas"])
    n = len(office.ZONES)
    raw = np.r_[np.full(n, 21.0), np.full(n, 40.0), 10.0, 50.0, 0.0, 1, 2, 13, 20, 2, 3.6e6, 0.0]
    obs, info = b._observe(raw)
    s_h, c_h, _ = interface.layout(n)["clock"][0]
    hour = 13 + 20 / 60
    assert obs[s_h] == pytest.approx(np.sin(2 * np.pi * hour / 24), abs=1e-6)
    assert obs[c_h] == pytest.approx(np.cos(2 * np.pi * hour / 24), abs=1e-6)
    assert info["hour"] == 13 and info["carbon"] == 24 + 13, "carbon is hourly: the integer hour"


class _FakeSim:
    def __init__(self, complete=False):
        self.simulation_complete = complete

    def failed(self):
        return False


class _FakeEplusEnv:
    """What finish_late_step touches of Sinergym's EplusEnv: queues, counters, the simulator."""

    def __init__(self, complete=False, action_in=True):
        import queue
        self.energyplus_simulator = _FakeSim(complete)
        self.obs_queue, self.info_queue, self.act_queue = (queue.Queue(maxsize=1) for _ in range(3))
        self.timestep, self.last_action, self.last_obs, self.last_info = 5, None, {"T": 1.0}, {}
        self.action_in = action_in


def test_a_step_sinergym_gave_up_on_is_finished_not_read_one_step_late():
    """Sinergym waits 2 s for EnergyPlus and then returns the previous state; a state that
    comes later must be read by this step (else every later observation lags its action)."""
    import threading
    action = np.zeros(4, np.float32)

    def late_env(**kw):
        env = _FakeEplusEnv(**kw)
        env.last_action = action  # Sinergym queued the action, then the 2-s wait ran out
        return env, env.last_obs

    env, prev = late_env()
    threading.Timer(0.3, lambda: (env.obs_queue.put({"T": 2.0, "RH": 0.5}), env.info_queue.put({"i": 1}))).start()
    obs = office.finish_late_step(env, action, prev, wait_s=5.0, poll_s=0.05)
    np.testing.assert_array_equal(obs, np.array([2.0, 0.5], np.float32))
    assert env.timestep == 6 and env.last_obs == {"T": 2.0, "RH": 0.5} and env.last_info == {"i": 1}
    # the state came in time but its info did not: only the info is awaited
    env, prev = late_env()
    env.last_obs = {"T": 4.0}
    threading.Timer(0.2, lambda: env.info_queue.put({"i": 2})).start()
    assert office.finish_late_step(env, action, prev, wait_s=5.0, poll_s=0.05)[0] == 4.0
    assert env.last_info == {"i": 2} and env.obs_queue.empty()
    # the action did not get in (queue full at first): it is queued, then the state read
    env = _FakeEplusEnv()
    env.act_queue.put("previous action")
    threading.Timer(0.2, lambda: (env.act_queue.get(), env.obs_queue.put({"T": 3.0}), env.info_queue.put({}))).start()
    obs = office.finish_late_step(env, action, env.last_obs, wait_s=5.0, poll_s=0.05)
    assert env.act_queue.get_nowait() is action and obs[0] == 3.0
    # the real end of the run period: truncated stays (None), nothing waits for long
    done = _FakeEplusEnv(complete=True)
    assert office.finish_late_step(done, action, done.last_obs, wait_s=5.0) is None
    env, prev = late_env()
    threading.Timer(0.2, lambda: setattr(env.energyplus_simulator, "simulation_complete", True)).start()
    assert office.finish_late_step(env, action, prev, wait_s=5.0, poll_s=0.05) is None
    # a simulation that neither answers nor ends is an error, not a stale state
    env, prev = late_env()
    with pytest.raises(office.BuildingTimeoutError, match="no next state for 0.3 s"):
        office.finish_late_step(env, action, prev, wait_s=0.3, poll_s=0.05)


def test_a_reset_that_sinergym_filled_with_a_random_state_reads_the_real_one():
    import threading
    real = np.array([1.0], np.float32)
    # in time: nothing to do
    env = _FakeEplusEnv()
    raw, info = office.finish_late_reset(env, real, {"timestep": 0, "month": 1})
    assert raw is real and info == {"timestep": 0, "month": 1}
    # the state came after the 10-s wait (info in time): it is waiting in the queue
    env = _FakeEplusEnv()
    env.obs_queue.put({"T": 7.0})
    raw, info = office.finish_late_reset(env, np.array([99.0], np.float32), {"timestep": 0, "month": 1})
    assert raw[0] == 7.0 and env.obs_queue.empty() and info["month"] == 1
    # neither came in time: both are awaited
    env = _FakeEplusEnv()
    threading.Timer(0.2, lambda: (env.obs_queue.put({"T": 8.0}), env.info_queue.put({"month": 1}))).start()
    raw, info = office.finish_late_reset(env, np.array([99.0], np.float32), {"timestep": 0}, wait_s=5.0, poll_s=0.05)
    assert raw[0] == 8.0 and info == {"month": 1}
