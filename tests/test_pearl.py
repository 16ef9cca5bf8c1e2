"""Chapter 5 building blocks that need no building: reward, RBC, random walk, the
probabilistic ensemble, MPPI and max-variance system identification."""

import numpy as np
import pytest
import torch

from thesislib.agents import baselines as BL
from thesislib.agents import pearl as P
from thesislib.envs.buildings import reward as RW
from thesislib.presets import PEARLConfig


def test_reward_matches_the_thesis_formula():
    temps = np.array([[18.0, 21.0, 25.5], [19.0, 24.0, 22.0]])
    # zone 1: 1 below 19 -> -min(1, 36) = -1; zone 3: 1.5 above 24 -> -min(42.25, 2.25) = -2.25
    np.testing.assert_allclose(RW.temperature_term(temps), [-3.25, 0.0])
    r = RW.reward(energy=[2000.0, 1000.0], carbon=[500.0, 100.0], zone_temperatures=temps)
    np.testing.assert_allclose(r, [-0.001 * 2000 * 500 - 3.25, -0.001 * 1000 * 100])
    assert RW.emissions_term(10.0, 0.0) == 0.0, "no carbon, no emissions penalty"


def test_rbc_follows_its_rule():
    sp = np.array([22.0, 22.0, 22.0, 21.0, 23.0])
    T = np.array([21.2, 22.8, 22.0, 20.0, 25.0])
    np.testing.assert_allclose(BL.rbc_action(sp, T), [22.5, 21.5, 22.0, 21.5, 22.5])
    with pytest.raises(ValueError):
        BL.rbc_action(sp, T[:2])


def test_random_walk_stays_in_bounds_and_steps_at_most_delta():
    rng = np.random.default_rng(0)
    a = np.zeros(3)
    for _ in range(500):
        b = BL.random_walk(a, -1.0, 1.0, 0.1, rng)
        assert np.all(np.abs(b - a) <= 0.1 + 1e-12) and np.all(np.abs(b) <= 1)
        a = b


def _toy_data(n=400, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (n, 1))
    y = np.sin(3 * x) + 0.05 * rng.standard_normal((n, 1))
    return x.astype(np.float32), y.astype(np.float32)


def test_ensemble_nll_falls_and_is_uncertain_off_data():
    """Trained where x < 0, the members agree there and disagree off the data (x near
    1, still inside the fixed input bounds [-1, 1], the only inputs PEARL ever sees)."""
    torch.manual_seed(0)
    x, y = _toy_data()
    keep = x[:, 0] < 0.0
    model = P.ProbabilisticEnsemble(1, 1, members=5, layers=3, width=64, y_bounds=(-1.5, 1.5))
    hist = P.fit_ensemble(model, x[keep], y[keep], epochs=80, batch_size=32, lr=3e-3)
    assert hist[-1] < hist[0] - 1.0
    with torch.no_grad():
        grid = torch.tensor([[-0.5], [-0.2], [0.9], [1.0]]).expand(5, 4, 1)
        mean, logvar = model(grid)
    epistemic = mean.var(0).squeeze(-1)  # disagreement between members
    assert epistemic[2:].min() > 5 * epistemic[:2].max(), "members disagree off the data"
    pred = model.denormalise_y(mean.mean(0)).squeeze(-1)[:2]
    np.testing.assert_allclose(pred.numpy(), np.sin([-1.5, -0.6]), atol=0.15)


@pytest.mark.parametrize("warm_start", [False, True])
def test_mppi_finds_the_optimum_of_a_known_quadratic(warm_start):
    target = torch.tensor([0.4, -0.6])
    # a search restarted at mu^0 every step must get there within one call: a larger budget
    cfg = P.PlannerConfig(horizon=3, candidates=256, particles=1, iterations=12, warm_start=warm_start)
    planner = P.MPPIPlanner(2, cfg, seed=0)

    def step(s, a):  # the state is the last action
        return a

    def reward(s, a):
        return -((a - target) ** 2).sum(-1)

    for _ in range(5):  # replanning, as in MPC (from mu^0 each time, or from the shifted plan)
        action = planner.plan(step, reward, np.zeros(2))
    np.testing.assert_allclose(action, target.numpy(), atol=0.02)


def test_planner_starts_each_step_at_mu0_so_indifferent_actions_do_not_drift():
    """Where no action changes the return (a model indifferent to most of the cold office's
    15 setpoints), the thesis's planner, which starts every control step at mu^0 = 0, executes
    actions near mu^0; warm-starting from the shifted last plan instead lets the mean wander:
    each step adds its 5 iterations of elite noise to the plan the next step starts from, so
    the executed setpoints random-walk towards the action bounds (README, "Chapter 5")."""
    def run(warm_start):
        cfg = P.PlannerConfig(horizon=30, candidates=25, particles=1, warm_start=warm_start)
        planner = P.MPPIPlanner(15, cfg, seed=0)
        flat = lambda s, a: torch.zeros(s.shape[:-1])  # noqa: E731
        return np.array([planner.plan(lambda s, a: s, flat, np.zeros(1, np.float32)) for _ in range(60)])

    restart, warm = run(False), run(True)
    assert np.abs(restart).mean() < 0.2 and np.abs(warm).mean() > 0.3, (np.abs(restart).mean(), np.abs(warm).mean())
    assert np.abs(np.diff(warm, axis=0)).mean() > 2 * np.abs(np.diff(restart, axis=0)).mean()


def test_particles_are_tied_to_members_and_evaluated_in_one_batch():
    torch.manual_seed(0)
    model = P.ProbabilisticEnsemble(3, 2, members=2, layers=2, width=8)
    with torch.no_grad():
        model.min_logvar.fill_(-30), model.max_logvar.fill_(-29)  # almost deterministic
    step = P.ensemble_step(model, lambda s, a: torch.cat([s, a], -1), torch.Generator().manual_seed(0))
    s, a = torch.zeros(3, 4, 2), torch.ones(3, 4, 1)
    with torch.no_grad():
        out = step(s, a)
        mean, _ = model(torch.cat([s, a], -1).reshape(1, -1, 3).expand(2, -1, -1))
    expect = model.denormalise_y(mean)  # member k applied to everything
    for m in range(4):
        np.testing.assert_allclose(out[:, m], expect[m % 2].view(3, 4, 2)[:, m], atol=1e-5)
    with pytest.raises(ValueError, match="multiple"):
        step(torch.zeros(3, 3, 2), torch.ones(3, 3, 1))


def _explore(kind, steps=80, seed=0, warm_start=False):
    """A 2-D first-order system that follows its setpoints, s' = 0.7 s + 0.3 a (like zone
    temperatures following thermostat setpoints), explored by PEARL's max-variance system
    identification or by Lazic et al.'s random walk over the setpoints (safe step 0.1 per
    control step, a tenth of the range); returns the visited states."""
    rng = np.random.default_rng(seed)
    s = np.zeros(2, np.float32)
    visited = [s.copy()]
    if kind == "pearl":
        cfg = PEARLConfig(horizon_minutes=50, history=0, epochs=3, candidates=16, particles=4,
                          mppi_iterations=2, layers=2, width=32, ensemble=4, system_id_minutes=10 * steps,
                          warm_start=warm_start)
        # a reward linear in the state: its variance across particles is the model's uncertainty
        agent = P.PEARL(2, 2, lambda s, a: s.sum(-1), cfg, seed=seed)
    a = np.zeros(2)
    for _ in range(steps):
        if kind == "pearl":
            a = agent.act(s)
        else:
            a = BL.random_walk(a, -1.0, 1.0, 0.1, rng)
        s2 = (0.7 * s + 0.3 * np.asarray(a)).astype(np.float32)
        if kind == "pearl":
            agent.observe(s, a, s2)
        s = s2
        visited.append(s.copy())
    return np.array(visited)


def test_max_variance_system_id_covers_more_than_a_random_walk():
    torch.set_num_threads(1)

    def cells(visited):  # distinct 0.1 x 0.1 cells of the state space visited
        return len({tuple(c) for c in np.floor(visited / 0.1).astype(int)})

    # The max-variance objective steers exploration: with the search carried from step to
    # step (warm_start) it reaches twice a random walk's cells (52 / 54 vs 29 / 23). Started
    # at mu^0 every step, as the thesis's code plans, its 2 iterations from sigma 0.25 move
    # each action little and it covers about as many as the random walk (26 / 25; README,
    # "Chapter 5", system ID).
    mv = [cells(_explore("pearl", seed=s, warm_start=True)) for s in range(2)]
    rw = [cells(_explore("random", seed=s)) for s in range(2)]
    assert np.mean(mv) > 1.5 * np.mean(rw), (mv, rw)


def test_planner_flop_count():
    cfg = P.PlannerConfig()
    flops = P.planner_flops(cfg, d_in=10, d_out=4, layers=2, width=20)
    assert flops == (2 * 10 * 20 + 2 * 20 * 8) * 25 * 10 * 30 * 5


def test_pearl_with_history_commissions_then_plans_for_return():
    torch.set_num_threads(1)
    cfg = PEARLConfig(horizon_minutes=30, history=2, epochs=2, candidates=8, particles=4,
                      mppi_iterations=2, layers=2, width=16, ensemble=2, system_id_minutes=50)
    target = np.array([0.5, -0.5], np.float32)
    agent = P.PEARL(2, 2, lambda s, a: -((s - torch.as_tensor(target)) ** 2).sum(-1), cfg, seed=0)
    s = np.zeros(2, np.float32)
    phases = []
    for t in range(12):
        phases.append(agent.commissioning)
        a = agent.act(s)
        assert a.shape == (2,) and np.all(np.abs(a) <= 1)
        s2 = (0.7 * s + 0.3 * a).astype(np.float32)
        agent.observe(s, a, s2)
        s = s2
    assert phases[:5] == [True] * 5 and not any(phases[5:])
    assert agent.state(s).shape == (6,)
    # refit after every commissioning step (the first, a single transition, cannot be fitted),
    # then only at the end of a simulated day (144 steps away)
    assert len(agent.model_losses) == 4


def test_random_shooting_finds_a_known_quadratic_optimum_roughly():
    """MPC-DNN's planner: the best of many uniform sequences lands near the optimum, and
    MPPI (the same candidates, refined over iterations) lands nearer."""
    target = torch.tensor([0.4, -0.6])
    cfg = P.PlannerConfig(horizon=1, candidates=400, particles=1, iterations=5)  # N = 5 (Appendix C)

    def reward(s, a):
        return -((a - target) ** 2).sum(-1)

    rs = P.MPPIPlanner(2, cfg, seed=0).random_shooting(lambda s, a: a, reward, np.zeros(2))
    assert np.all(np.abs(rs) <= 1) and np.linalg.norm(rs - target.numpy()) < 0.15
    m = P.MPPIPlanner(2, cfg, seed=0).plan(lambda s, a: a, reward, np.zeros(2))
    assert np.linalg.norm(m - target.numpy()) < np.linalg.norm(rs - target.numpy())


def test_deterministic_network_fits_with_mse():
    torch.manual_seed(0)
    x, y = _toy_data()
    model = P.ProbabilisticEnsemble(1, 1, members=1, layers=3, width=64)
    hist = P.fit_ensemble(model, x, y, epochs=40, batch_size=32, lr=3e-3, deterministic=True)
    assert hist[-1] < 0.1 * hist[0]
    x = torch.tensor([[[0.5]]])
    with torch.no_grad():
        out = model.sample(x, deterministic=True)
        mean, logvar = model(x)
        zero_noise = model.sample(x, eps=torch.zeros_like(mean))
        noisy = model.sample(x, torch.Generator().manual_seed(1))
    assert float(out) == pytest.approx(float(model.denormalise_y(mean))), "the mean, in raw units"
    assert float(out) == float(zero_noise), "a deterministic prediction is the sample without noise"
    assert float(noisy) != float(out), "a stochastic sample adds noise (its std is exp(logvar / 2) > 0)"
    assert abs(float(out) - np.sin(1.5)) < 0.15


def test_decomposition_variants_and_bad_options():
    cfg = PEARLConfig(horizon_minutes=20, history=0, epochs=1, candidates=4, particles=2, mppi_iterations=2,
                      layers=2, width=8, ensemble=2, system_id_minutes=20)
    reward = lambda s, a: -(s ** 2).sum(-1)  # noqa: E731
    with pytest.raises(ValueError, match="random_walk"):
        P.PEARL(2, 2, reward, PEARLConfig(probabilistic=False), seed=0)
    with pytest.raises(ValueError, match=r"PEARLConfig.planner must be one of \('mppi', 'random_shooting'\)"):
        P.PEARL(2, 2, reward, PEARLConfig(planner="cem"), seed=0)
    import dataclasses

    det = P.PEARL(2, 2, reward, dataclasses.replace(cfg, probabilistic=False, system_id="random_walk",
                                                    planner="random_shooting"), seed=0)
    assert det.model.members == 1 and det.planner.cfg.particles == 1
    s, actions = np.zeros(2, np.float32), []
    for _ in range(4):
        a = det.act(s)
        actions.append(a)
        s2 = (0.7 * s + 0.3 * a).astype(np.float32)
        det.observe(s, a, s2)
        s = s2
    steps = np.diff(np.array(actions[:2]), axis=0)
    assert np.all(np.abs(steps) <= cfg.random_walk_delta + 1e-6), "commissioning is a random walk"
    assert np.all(np.abs(actions[-1]) <= 1)


def test_open_loop_error_falls_with_a_fitted_model():
    """The system-ID experiment's planning error: a model fitted on a first-order system
    predicts a held-out trajectory of it much better than an untrained one."""
    torch.manual_seed(0)
    cfg = PEARLConfig(horizon_minutes=50, history=0, epochs=30, lr=3e-3, layers=2, width=32, ensemble=2, particles=2)
    agent = P.PEARL(2, 2, lambda s, a: s.sum(-1), cfg, seed=0)
    rng = np.random.default_rng(0)

    def trajectory(n):
        s, obs, act = np.zeros(2, np.float32), [np.zeros(2, np.float32)], []
        for _ in range(n):
            a = rng.uniform(-1, 1, 2).astype(np.float32)
            s = (0.7 * s + 0.3 * a).astype(np.float32)
            obs.append(s)
            act.append(a)
        return np.array(obs), np.array(act)

    hold_obs, hold_act = trajectory(60)
    untrained = agent.open_loop_error(hold_obs, hold_act, horizon=5, dims=slice(0, 2), every=5)
    train_obs, train_act = trajectory(300)
    for t in range(300):
        agent.observe(train_obs[t], train_act[t], train_obs[t + 1], refit=False)
    agent.fit()
    fitted = agent.open_loop_error(hold_obs, hold_act, horizon=5, dims=slice(0, 2), every=5)
    assert fitted < 0.1 and fitted < 0.3 * untrained, (fitted, untrained)
    with pytest.raises(ValueError, match="one more row"):
        agent.open_loop_error(hold_obs[:-1], hold_act, horizon=5, dims=slice(0, 2))


def test_rbc_nudges_thermostats_and_holds_other_controls():
    from thesislib.experiments.ch05_runs import RBC

    class TwoZonesOneAHU:  # 2 thermostats in [16, 26] C, one AHU temperature in Energym's [10, 30] C
        thermostats = np.array([True, True, False])
        lo, hi = np.array([16.0, 16.0, 10.0]), np.array([26.0, 26.0, 30.0])
        initial_setpoints = np.array([20.0, 20.0, 38.4])  # the IDF's value, outside Energym's bounds
        default_setpoints = np.array([20.0, 20.0, 20.0])  # Energym's defaults

        def thermostat_temperatures(self, T):
            return np.array([T[0], T[1:].mean()])  # the second thermostat serves two zones

    rbc = RBC(TwoZonesOneAHU())
    a = rbc.act({"zone_temperatures": np.array([20.0, 23.0, 23.0])})
    sp = 16 + (a[:2] + 1) / 2 * 10
    np.testing.assert_allclose(sp, [22.5, 21.5])
    assert 10 + (a[2] + 1) / 2 * 20 == pytest.approx(20.0), "the AHU is held at Energym's default"


def test_rbc_sensitivity_row_holds_the_ahu_flow_and_nothing_else():
    from thesislib.experiments.ch05_runs import RBC

    class ThermostatFlowTemperature:  # a thermostat in [16, 26] C, an AHU flow in [0, 1], an AHU temperature
        thermostats, flows = np.array([True, False, False]), np.array([False, True, False])
        lo, hi = np.array([16.0, 0.0, 10.0]), np.array([26.0, 1.0, 30.0])
        default_setpoints = np.array([20.0, 1.0, 20.0])

        def thermostat_temperatures(self, T):
            return T[:1]

    info = {"zone_temperatures": np.array([22.0])}
    default, mid = RBC(ThermostatFlowTemperature()).act(info), RBC(ThermostatFlowTemperature(), flow=0.5).act(info)
    assert default[1] == pytest.approx(1.0) and mid[1] == pytest.approx(0.0), "flow 1 -> +1; flow 0.5 -> mid-range"
    assert default[[0, 2]].tolist() == mid[[0, 2]].tolist()
    with pytest.raises(ValueError, match=r"AHU flow must lie in \[0, 1\]"):
        RBC(ThermostatFlowTemperature(), flow=1.5)


def test_building_run_resumes_from_its_checkpoint_exactly(tmp_path, monkeypatch):
    """A PEARL run killed after its first daily checkpoint resumes (EnergyPlus replays the
    stored actions) and ends with the same numbers as an uninterrupted run."""
    pytest.importorskip("sinergym")
    from fixtures.killed import killed_after_first_checkpoint
    from thesislib.experiments import ch05_runs as BR
    from thesislib.presets import get_preset
    from thesislib.results import RunContext

    monkeypatch.setattr(BR, "CHECKPOINT_DAYS", 1)
    cfg = BR.BuildingRunConfig(controller="pearl", building="office_mediterranean", days=2, start=(10, 1),
                               pearl=get_preset("smoke").buildings.pearl)
    whole = BR.run_building(cfg, RunContext(tmp_path / "whole", "run", "a"))

    ctx = killed_after_first_checkpoint(tmp_path / "killed", lambda c: BR.run_building(cfg, c), monkeypatch)
    assert ctx.resume()[1] == 144
    resumed = BR.run_building(cfg, ctx)
    for key in ("emissions_t", "reward", "daily_reward", "daily_mean_temperature", "steps"):
        assert resumed[key] == whole[key], key


# ------------------------------------------------------------------ devices, generators, checkpoints
FACTORIES = {"zeros", "ones", "full", "empty", "rand", "randn", "randint", "randperm", "as_tensor", "tensor",
             "arange", "eye", "linspace", "zeros_like", "ones_like", "full_like", "rand_like", "randn_like"}


class _FactoryDevices(torch.overrides.TorchFunctionMode):
    """Records every tensor factory call and the device it asked for (None: the default
    device, which is the CPU even when the agent is on a GPU)."""

    def __init__(self):
        super().__init__()
        self.calls = []

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        name = getattr(func, "__name__", "")
        if name in FACTORIES and not name.endswith("_like"):
            self.calls.append((name, kwargs.get("device")))
        return func(*args, **kwargs)


def _tiny_cfg(**kw):
    base = dict(horizon_minutes=30, history=1, epochs=2, candidates=8, particles=4, mppi_iterations=2,
                layers=2, width=16, ensemble=2, system_id_minutes=40)
    return PEARLConfig(**(base | kw))


def _drive(agent, steps, s=None):
    s = np.zeros(2, np.float32) if s is None else s
    actions = []
    for _ in range(steps):
        a = agent.act(s)
        actions.append(a)
        s2 = (0.7 * s + 0.3 * a).astype(np.float32)
        agent.observe(s, a, s2)
        s = s2
    return np.array(actions), s


DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("variant", [{}, {"probabilistic": False, "system_id": "random_walk",
                                          "planner": "random_shooting"}])
def test_every_tensor_pearl_makes_is_on_its_device(device, variant):
    """Parameters, buffers, generators and the planner's mean are on the agent's device,
    and every tensor created while commissioning, fitting, planning and scoring the model
    asks for that device explicitly (a factory call without ``device=`` would land on the
    CPU on a GPU machine)."""
    torch.set_num_threads(1)
    agent = P.PEARL(2, 2, lambda s, a: -(s ** 2).sum(-1), _tiny_cfg(**variant), seed=0, device=device)
    dev = torch.device(device)
    assert agent.device == dev
    tensors = [*agent.model.parameters(), *agent.model.buffers(), agent.planner.mean]
    assert all(t.device.type == dev.type for t in tensors)
    assert agent.gen.device.type == dev.type and agent.planner.gen.device.type == dev.type
    mode = _FactoryDevices()
    with mode:
        actions, s = _drive(agent, 8)  # 4 commissioning steps with refits, then planning
        obs = np.cumsum(np.full((12, 2), 0.1, np.float32), 0)
        err = agent.open_loop_error(obs, np.zeros((11, 2), np.float32), horizon=2, dims=slice(0, 2), every=2)
    assert mode.calls, "the mode saw the factory calls"
    undirected = [c for c in mode.calls if c[1] is None or torch.device(c[1]).type != dev.type]
    assert not undirected, undirected
    assert actions.dtype == np.float32 and actions.shape == (8, 2) and np.isfinite(err)
    assert all(t.device.type == dev.type for t in [*agent.model.parameters(), *agent.model.buffers()])
    for group in agent.opt.state.values():
        assert all(v.device.type == dev.type for k, v in group.items() if k != "step")


def test_pearl_leaves_torchs_global_generator_alone():
    """Building and running an agent neither reseeds nor draws from torch's global RNG;
    its weights depend on its own seed only."""
    torch.manual_seed(1234)
    before = torch.get_rng_state()
    agent = P.PEARL(2, 2, lambda s, a: s.sum(-1), _tiny_cfg(), seed=7)
    _drive(agent, 6)
    assert torch.equal(torch.get_rng_state(), before)
    torch.manual_seed(99)
    again = P.PEARL(2, 2, lambda s, a: s.sum(-1), _tiny_cfg(), seed=7)
    other = P.PEARL(2, 2, lambda s, a: s.sum(-1), _tiny_cfg(), seed=8)
    w = lambda a: torch.cat([p.detach().flatten() for p in a.model.parameters()])  # noqa: E731
    assert torch.equal(w(P.PEARL(2, 2, lambda s, a: s.sum(-1), _tiny_cfg(), seed=7)), w(again))
    assert not torch.equal(w(again), w(other))


def test_plan_rejects_an_unknown_objective():
    planner = P.MPPIPlanner(2, P.PlannerConfig(horizon=2, candidates=4, particles=2, iterations=1))
    with pytest.raises(ValueError, match=r"unknown planning objective 'varaince'; choose from \('return', 'variance'\)"):
        planner.plan(lambda s, a: a, lambda s, a: a.sum(-1), np.zeros(2), objective="varaince")
    for objective in ("return", "variance"):
        assert planner.plan(lambda s, a: a, lambda s, a: a.sum(-1), np.zeros(2), objective=objective).shape == (2,)


def test_checkpoint_loads_weights_only_and_continues_exactly(tmp_path):
    """``state_dict`` holds tensors and plain values only: it loads with
    ``torch.load(weights_only=True)`` and the restored agent acts exactly as the original."""
    torch.set_num_threads(1)
    whole = P.PEARL(2, 2, lambda s, a: -(s ** 2).sum(-1), _tiny_cfg(), seed=3)
    _, s = _drive(whole, 6)
    torch.save(whole.state_dict(), tmp_path / "agent.pt")
    state = torch.load(tmp_path / "agent.pt", weights_only=True, map_location="cpu")
    resumed = P.PEARL(2, 2, lambda s, a: -(s ** 2).sum(-1), _tiny_cfg(), seed=999)
    resumed.load_state_dict(state)
    a_whole, _ = _drive(whole, 4, s.copy())
    a_resumed, _ = _drive(resumed, 4, s.copy())
    np.testing.assert_array_equal(a_whole, a_resumed)
    assert whole.t == resumed.t == 10 and len(resumed.X) == 10


def test_cuda_without_a_gpu_is_a_clear_error(monkeypatch):
    from thesislib import utils
    from thesislib.experiments import ch05_runs as BR

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(RuntimeError, match="device 'cuda' was asked for but torch sees no CUDA GPU"):
        utils.select_device("cuda")
    assert utils.select_device("auto") == torch.device("cpu")
    with pytest.raises(RuntimeError, match="configured for device 'cuda' but torch sees no CUDA GPU"):
        utils.run_device("cuda")
    with pytest.raises(ValueError, match="resolve 'auto' with select_device"):
        utils.run_device("auto")

    class Building:
        obs_dim, action_dim = 40, 18
        layout = {"zone_temperatures": slice(0, 18), "energy_kwh": 38, "carbon": 37, "clock": ((30, 31, 144.0),)}
        obs_bounds = (np.full(40, -5.0), np.full(40, 5.0))

    with pytest.raises(RuntimeError, match="no CUDA GPU"):
        BR._agent(BR.VARIANTS["pearl"], Building(), _tiny_cfg(), 0, "cuda")
    assert BR._agent(BR.VARIANTS["pearl"], Building(), _tiny_cfg(), 0, "cpu").device == torch.device("cpu")


# ------------------------------------------------------------------ fixed-bound model (issue: blind after commissioning)
def _toy_building_obs(T, solar, hour, doy, energy):
    """An observation of a 2-zone building laid out as every Chapter 5 building's."""
    from thesislib.envs.buildings import interface

    return interface.observation(T, [40.0, 40.0], 8.0, 70.0, solar, hour, doy, 600.0, energy, 0.0)


def _toy_building_step(T, a, solar):
    """Zones relax towards their setpoints (16-26 C), warmed by the sun; energy follows the effort."""
    sp = 16 + (np.asarray(a) + 1) / 2 * 10
    T2 = T + 0.2 * (sp - T) + 0.002 * solar
    return T2, float(0.5 * np.abs(sp - T).sum())


def _night_commissioned_agent(seed=0):
    from thesislib.envs.buildings import interface

    low, high = interface.obs_bounds(2, outdoor_t=(-10.0, 40.0), peak_kw=60.0, gas_peak_kw=60.0)
    lay = interface.layout(2)
    cfg = PEARLConfig(horizon_minutes=10, history=0, epochs=25, candidates=8, particles=2, mppi_iterations=2,
                      layers=3, width=64, ensemble=2, system_id_minutes=180)
    agent = P.PEARL(len(low), 2, lambda s, a: -s[..., 0], cfg, obs_low=low, obs_high=high, clock=lay["clock"],
                    seed=seed)
    rng = np.random.default_rng(seed)
    T, energy = np.array([18.0, 19.0]), 0.0
    for k in range(18):  # 00:00-03:00 on 1 January: no sun, the date features never move
        obs = _toy_building_obs(T, 0.0, k / 6, 1, energy)
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        T, energy = _toy_building_step(T, a, 0.0)
        agent.observe(obs, a, _toy_building_obs(T, 0.0, (k + 1) / 6, 1, energy))
    return agent, lay


def test_after_a_night_of_commissioning_noon_predictions_still_depend_on_the_action():
    """The regression test of the 'blind model': commissioned on 3 night hours (solar 0,
    constant date features), the model's one-step predictions at noon on day 10 still
    differ across actions by a clearly non-zero amount (the true spread is ~2 C)."""
    torch.set_num_threads(1)
    agent, lay = _night_commissioned_agent()
    assert not agent.commissioning
    noon = _toy_building_obs(np.array([20.0, 20.0]), 600.0, 12.0, 10, 2.0)
    rng = np.random.default_rng(1)
    actions = torch.as_tensor(rng.uniform(-1, 1, (64, 1, 2)), dtype=torch.float32).expand(64, 2, 2)
    s0 = torch.as_tensor(agent.state(noon)).expand(64, 2, -1)
    with torch.no_grad():
        nxt = agent._step_fn(torch.Generator().manual_seed(0))(s0, actions)
    T = nxt[..., lay["zone_temperatures"]].mean(1)  # particle mean, per candidate and zone
    spread = (T.max(0).values - T.min(0).values).min()
    assert float(spread) > 0.3, f"predictions at noon barely depend on the action (spread {float(spread):.4f} C)"
    # the prediction moves with the setpoint in the right direction
    lo_hi = torch.tensor([[[-1.0, -1.0]], [[1.0, 1.0]]]).expand(2, 2, 2)
    with torch.no_grad():
        pair = agent._step_fn(torch.Generator().manual_seed(0))(s0[:2], lo_hi)[..., lay["zone_temperatures"]]
    assert float(pair[1].mean() - pair[0].mean()) > 0.3


def test_calendar_is_advanced_analytically_and_states_stay_in_bounds():
    """The calendar columns are not learned: the model predicts every other column, and a
    rollout rotates the (sin, cos) pairs by 2 pi / period per step; sampled states are
    clipped to the observation bounds."""
    torch.set_num_threads(1)
    agent, lay = _night_commissioned_agent()
    clock_cols = [c for i, j, _ in lay["clock"] for c in (i, j)]
    assert agent.model.d_out == agent.obs_dim - 4 and not set(clock_cols) & set(agent.learned.tolist())
    obs = _toy_building_obs(np.array([20.0, 20.0]), 300.0, 12.0, 10, 2.0)
    s = torch.as_tensor(agent.state(obs)).expand(3, 2, -1)
    a = torch.zeros(3, 2, 2)
    step = agent._step_fn(torch.Generator().manual_seed(0))
    with torch.no_grad():
        for _ in range(6):  # one hour
            s = step(s, a)
    expect = _toy_building_obs(np.array([20.0, 20.0]), 300.0, 13.0, 10, 2.0)
    np.testing.assert_allclose(s[0, 0, clock_cols[:2]].numpy(), expect[clock_cols[:2]], atol=1e-5)
    np.testing.assert_allclose(s[0, 0, clock_cols[2:]].numpy(), expect[clock_cols[2:]], atol=1e-3)
    with torch.no_grad():  # huge noise: samples must still land inside the bounds
        agent.model.min_logvar.fill_(5.0), agent.model.max_logvar.fill_(6.0)
        wild = agent._step_fn(torch.Generator().manual_seed(0))(s, a)[0]
    low, high = torch.as_tensor(agent.obs_low), torch.as_tensor(agent.obs_high)
    assert torch.all(wild >= low - 1e-6) and torch.all(wild <= high + 1e-6)
    assert float((wild[:, agent.learned] == high[agent.learned]).float().mean()) > 0.1, "some samples were clipped"


def test_open_loop_error_does_not_depend_on_earlier_evaluations():
    """Each system-ID snapshot draws its particle noise from its own seeded generator."""
    torch.set_num_threads(1)
    agent = P.PEARL(2, 2, lambda s, a: s.sum(-1), _tiny_cfg(history=0), seed=0)
    _drive(agent, 6)
    obs = np.cumsum(np.full((20, 2), 0.05, np.float32), 0)
    act = np.zeros((19, 2), np.float32)
    first = agent.open_loop_error(obs, act, horizon=3, dims=slice(0, 2), every=2, seed=5)
    agent.open_loop_error(obs, act, horizon=3, dims=slice(0, 2), every=2, seed=6)  # another snapshot between
    assert agent.open_loop_error(obs, act, horizon=3, dims=slice(0, 2), every=2, seed=5) == first


def test_no_change_error_is_the_mean_absolute_change_over_the_horizon():
    obs = np.arange(10, dtype=np.float32)[:, None] * np.array([[1.0, 2.0]], np.float32)
    # from every start, the changes over a 2-step horizon are 1, 2 (column 0) and 2, 4 (column 1)
    assert P.persistence_error(obs, horizon=2, dims=[0, 1], every=3) == pytest.approx((1 + 2 + 2 + 4) / 4)
    assert P.persistence_error(obs, horizon=2, dims=[0], every=1, history=2) == pytest.approx(1.5)


def _cold_office_branches(days: int, t0: int, seed: int = 1):
    """EnergyPlus's cold office under a random walk of setpoints (delta 0.1) for ``t0`` steps,
    then every setpoint held at its highest (+1) or lowest (-1) for one hour: the
    observations and actions of the walk, and the observation one hour after ``t0`` under each."""
    from thesislib.agents.baselines import random_walk
    from thesislib.envs.buildings import make_building

    after, walk = {}, None
    for a_end in (1.0, -1.0):
        rng, obs, acts = np.random.default_rng(seed), [], []
        with make_building("office_cold", days=days, start=(1, 1), seed=seed) as b:
            o, _ = b.reset()
            a = np.zeros(b.action_dim)
            for t in range(t0):
                obs.append(o)
                a = random_walk(a, -1, 1, 0.1, rng)
                acts.append(a.astype(np.float32))
                o, *_ = b.step(acts[-1])
            obs.append(o)
            for _ in range(6):
                o, *_ = b.step(np.full(b.action_dim, a_end, np.float32))
            after[a_end] = o
            layout, bounds = b.layout, b.obs_bounds
        if walk is not None:  # EnergyPlus is deterministic: both branches share the walk
            np.testing.assert_allclose(np.array(obs), walk[0], atol=1e-4)
        walk = np.array(obs), np.array(acts)
    return walk[0], walk[1], after, layout, bounds


def _heating_response(cfg, train_days: int = 4):
    """(predicted, EnergyPlus) mean comfort-zone temperature one hour after day
    ``train_days + 1``, 07:00, under the highest and the lowest setpoints, for a model with
    ``cfg`` trained on ``train_days`` of a random walk."""
    from thesislib.envs.buildings.interface import STEPS_PER_DAY, stack_history
    from thesislib.envs.buildings.reward import torch_reward

    torch.set_num_threads(1)
    t0 = train_days * STEPS_PER_DAY + 42
    O, A, after, lay, (low, high) = _cold_office_branches(train_days + 1, t0)
    agent = P.PEARL(O.shape[1], A.shape[1], torch_reward(lay), cfg, obs_low=low, obs_high=high, clock=lay["clock"],
                    seed=0)
    for t in range(train_days * STEPS_PER_DAY):
        # refitted at the end of commissioning and daily (PEARL also refits after every
        # commissioning step; with those 18 refits too the change model was 1.4 C off, README)
        agent.observe(O[t], A[t], O[t + 1],
                      refit=t + 1 == agent.commissioning_steps or (t + 1) % STEPS_PER_DAY == 0)
    s = torch.as_tensor(stack_history(list(O[t0 - cfg.history:t0 + 1]), cfg.history)).expand(2, 10, -1)
    a = torch.tensor([1.0, -1.0]).view(2, 1, 1).expand(2, 10, A.shape[1])
    step = agent._step_fn(torch.Generator().manual_seed(0))
    with torch.no_grad():
        for _ in range(6):
            s = step(s, a)
    zones = lay["zone_temperatures"]
    pred = s[..., zones].mean(dim=(1, 2)).numpy()  # particle and zone mean: highest, lowest
    return pred, np.array([after[1.0][zones].mean(), after[-1.0][zones].mean()])


def test_cold_office_change_model_learns_the_heating_response():
    """PEARL's ``predict_delta`` option in EnergyPlus's cold office: trained on 4 days of
    random-walk setpoints (PEARL's network, refitted once commissioning ends and then
    daily), the change model's 1-hour prediction from a held-out morning (day 5, 07:00) is
    warmer under the highest setpoints than under the lowest, by a clearly non-zero
    amount, and within 1 C of EnergyPlus under each. Measured: EnergyPlus 19.90 / 17.60 C;
    the change model 19.17 / 18.29 C; the thesis's next-state model (the presets' default)
    18.18 / 16.04 C, 1.7 C too cold under the highest setpoints (README, "Chapter 5")."""
    pytest.importorskip("sinergym")
    import dataclasses

    from thesislib.presets import get_preset

    pred, true = _heating_response(dataclasses.replace(get_preset("default").buildings.pearl, predict_delta=True))
    assert true[0] - true[1] > 1.0, f"EnergyPlus barely responds to heating here ({true})"
    assert pred[0] - pred[1] > 0.25, f"the model's temperature hardly rises with the setpoint: {pred} (EnergyPlus {true})"
    assert np.all(np.abs(pred - true) < 1.0), f"predicted {pred}, EnergyPlus {true}"


def test_pearl_plans_with_the_configured_temperature_and_rejects_a_negative_one():
    cfg = PEARLConfig(horizon_minutes=20, epochs=1, candidates=4, particles=2, mppi_iterations=1,
                      layers=2, width=8, ensemble=2, temperature=0.5)
    agent = P.PEARL(2, 1, lambda s, a: -(s ** 2).sum(-1), cfg, seed=0)
    assert agent.planner.settings.tau == 0.5
    with pytest.raises(ValueError, match="temperature"):
        PEARLConfig(temperature=-1.0)


def test_fast_tanh_is_tanh_and_so_is_its_gradient():
    x = torch.linspace(-12, 12, 10_001, requires_grad=True)
    y = P.tanh(x)
    np.testing.assert_allclose(y.detach(), torch.tanh(x).detach(), atol=2.5e-7, rtol=0)
    (g,) = torch.autograd.grad(y.sum(), x)
    np.testing.assert_allclose(g, 1 - torch.tanh(x).detach() ** 2, atol=5e-7, rtol=0)
    model = P.ProbabilisticEnsemble(3, 2, members=2, layers=2, width=8)
    assert isinstance(model.act, P.Tanh), "tanh hidden layers use the fast form"


def _planning_pair(engine_b="compiled", **kw):
    """Two agents with the same seed and data, on the eager and on ``engine_b``'s engine."""
    torch.set_num_threads(1)
    agents = [P.PEARL(2, 2, lambda s, a: -((s - 0.3) ** 2).sum(-1), _tiny_cfg(engine=e, **kw), seed=4)
              for e in ("eager", engine_b)]
    rng = np.random.default_rng(0)
    for _ in range(6):
        s, a = rng.uniform(-1, 1, 2).astype(np.float32), rng.uniform(-1, 1, 2).astype(np.float32)
        for agent in agents:
            agent.observe(s, a, (0.7 * s + 0.3 * a).astype(np.float32))
    return agents


@pytest.mark.parametrize("probabilistic", [True, False])
def test_compiled_planner_step_and_returns_agree_with_eager(probabilistic):
    """The compiled particle step and reward give the eager engine's states and returns
    (fp32, within 1e-5) from the same model, noise generator state and candidates."""
    kw = {} if probabilistic else dict(probabilistic=False, system_id="random_walk", planner="random_shooting")
    eager, compiled = _planning_pair(**kw)
    for name, p in eager.model.state_dict().items():
        torch.testing.assert_close(p, compiled.model.state_dict()[name], rtol=0, atol=0)
    M = 1 if not probabilistic else 4
    U = torch.rand(8, 3, 2, generator=torch.Generator().manual_seed(1)) * 2 - 1
    s0 = torch.as_tensor(eager.state(np.array([0.2, -0.4], np.float32)))
    G = []
    for agent in (eager, compiled):
        gen = torch.Generator().manual_seed(7)
        with torch.no_grad():
            G.append(agent.planner.rollout(agent._step_fn(gen), agent._planning_reward, s0, U))
    assert G[0].shape == (8, M)
    torch.testing.assert_close(G[1], G[0], rtol=1e-5, atol=1e-5)
    assert isinstance(compiled._engine()[0], P._Compiled) and compiled._engine()[0].compiled is not None
    assert not isinstance(eager._engine()[0], P._Compiled)


def test_compiled_planner_falls_back_to_eager_with_one_warning(monkeypatch):
    """Where compilation fails, the agent warns once and plans eagerly: its actions are the
    eager agent's exactly."""
    def broken(fn, **kw):
        def call(*args):
            raise RuntimeError("no C++ compiler\nsecond line")
        return call

    monkeypatch.setattr(torch, "compile", broken)
    eager, fallback = _planning_pair()
    s = np.array([0.1, 0.2], np.float32)
    with pytest.warns(RuntimeWarning, match="compiled planner is unavailable .*no C\\+\\+ compiler.*planning eagerly"):
        a_fallback = fallback.act(s)
    np.testing.assert_array_equal(a_fallback, eager.act(s))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no second warning
        np.testing.assert_array_equal(fallback.act(s), eager.act(s))


def test_an_input_error_is_raised_not_taken_for_a_compiler_failure():
    _, compiled = _planning_pair()
    step = compiled._step_fn(torch.Generator().manual_seed(0))
    with pytest.raises(RuntimeError):
        step(torch.zeros(2, 4, 5), torch.zeros(2, 4, 2))  # a state of the wrong width
    assert compiled._engine()[0].compiled is not None, "a bad input does not switch the engine off"


def test_engine_eager_environment_variable_and_bad_engine(monkeypatch):
    monkeypatch.setenv("THESISLIB_ENGINE", "eager")
    _, forced = _planning_pair()
    assert not isinstance(forced._engine()[0], P._Compiled)
    with pytest.raises(ValueError, match="PEARLConfig.engine must be one of"):
        PEARLConfig(engine="jit")
