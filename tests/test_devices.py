"""``--device`` reaches every torch run of Chapters 2 and 5, and asking for CUDA without
a GPU is a clear error before anything runs.

Without a GPU the CUDA path itself cannot run here: the CPU tests check that each run
reads its config's device (a run configured for CUDA fails on its first line), that the
experiments put the notebook's device into every config, and that sb3's networks are
where they were asked to be. The last test runs each experiment on CUDA where there is one."""

import dataclasses

import numpy as np
import pytest
import torch

from thesislib import utils
from thesislib.background import experiments as X
from thesislib.background import memory, offline, overestimation, planning, successor
from thesislib.presets import get_preset

#: each Chapter 2 torch experiment: (experiment function, run function, tiny config)
CH2 = {
    "overestimation": (X.overestimation_curves, overestimation.run_overestimation,
                       overestimation.OverestimationConfig(steps=40, hidden=8, start_steps=10, eval_every=20,
                                                           batch_size=8, eval_states=4)),
    "fb": (X.fb_zero_shot, successor.run_discrete_fb,
           successor.DiscreteFBConfig(transitions=300, d=4, hidden=16, steps=5, batch_size=16, goals=(-1,))),
    "continuum": (X.continuum_results, offline.run_continuum,
                  offline.ContinuumConfig(method="cql", transitions=200, steps=5, hidden=8, batch_size=16,
                                          eval_starts=2, episode_steps=5)),
    "planning": (X.planning_results, planning.run_planning,
                 planning.PlanningConfig(budget=8, horizon=3, episode_steps=3, episodes=1, model_transitions=200)),
    "memory": (X.memory_curves, memory.run_memory,
               memory.MemoryConfig(delay=2, updates=3, batch_size=8, hidden=8, eval_every=3)),
}


@pytest.fixture
def no_cuda(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)


@pytest.mark.parametrize("name", sorted(CH2))
def test_each_chapter2_run_reads_its_device(name, no_cuda):
    _, run, cfg = CH2[name]
    assert cfg.device == "cpu"
    with pytest.raises(utils.DeviceUnavailableError, match="configured for device 'cuda'"):
        run(dataclasses.replace(cfg, device="cuda"))
    with pytest.raises(ValueError, match="resolve 'auto'"):
        run(dataclasses.replace(cfg, device="auto"))
    assert isinstance(run(cfg), dict)  # the tiny config runs on the CPU


@pytest.mark.parametrize("name", sorted(CH2))
def test_experiments_put_the_device_into_every_config(name, monkeypatch):
    experiment = CH2[name][0]
    seen = []

    def fake_run_grid(specs, **_):
        seen.extend(specs)
        raise StopIteration  # the configs are all this test needs

    monkeypatch.setattr(X, "run_grid", fake_run_grid)
    with pytest.raises(StopIteration):
        experiment(get_preset("smoke").background, device="cuda")
    assert seen and {s.config.device for s in seen} == {"cuda"}


def test_cuda_without_a_gpu_stops_regenerate_before_any_notebook(no_cuda, monkeypatch, capsys):
    from thesislib import regenerate
    from thesislib.__main__ import main

    def never(*a, **k):
        raise AssertionError("a notebook was started")

    monkeypatch.setattr(regenerate, "run_notebook", never)
    rc = main(["regenerate", "--device", "cuda", "--preset", "smoke", "--chapters", "2", "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "device 'cuda' was asked for but torch sees no CUDA GPU; use --device cpu or --device auto" in err
    # a remote executor's workers are the machines that need CUDA: not checked here
    assert utils.resolve_device("cuda", "submitit") == "cuda"
    assert utils.resolve_device("auto", "local") == "cpu"
    with pytest.raises(utils.DeviceUnavailableError):
        utils.resolve_device("cuda", "local")


def test_sb3_agents_are_built_on_the_asked_device(no_cuda):
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    from thesislib.agents import model_free as MF
    from thesislib.presets import PPOConfig, SACConfig

    env = gym.make("Pendulum-v1")
    sac = MF.make_sac(env, SACConfig(width=8), seed=0, steps_per_day=10, buffer_size=50, device="cpu")
    ppo = MF.make_ppo(env, PPOConfig(width=8, batch_size=10), seed=0, steps_per_day=10, device="cpu")
    for model in (sac, ppo):
        assert model.device == torch.device("cpu")
        assert all(p.device.type == "cpu" for p in model.policy.parameters())
    with pytest.raises(utils.DeviceUnavailableError):
        MF.make_sac(env, SACConfig(width=8), seed=0, steps_per_day=10, buffer_size=50, device="cuda")
    with pytest.raises(utils.DeviceUnavailableError):
        MF.make_ppo(env, PPOConfig(width=8, batch_size=10), seed=0, steps_per_day=10, device="cuda")


def test_building_runs_carry_the_device():
    from thesislib.experiments.ch05_runs import BuildingRunConfig, SystemIDConfig

    assert BuildingRunConfig().device == "cpu" and SystemIDConfig().device == "cpu"


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
@pytest.mark.parametrize("name", sorted(CH2))
def test_each_chapter2_run_works_on_cuda(name):
    _, run, cfg = CH2[name]
    on_gpu = run(dataclasses.replace(cfg, device="cuda"))
    on_cpu = run(cfg)
    assert set(on_gpu) == set(on_cpu)
    flat = [v for v in on_gpu.values() if isinstance(v, float)]
    assert flat and all(np.isfinite(flat))
