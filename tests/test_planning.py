"""The package's one MPPI (:func:`thesislib.planning.mppi`), its settings, and the
observation-history stacking that PEARL and the model-free baselines share."""

import numpy as np
import pytest
import torch

from thesislib.envs.buildings.interface import CONTROL_STEP_MINUTES, STEPS_PER_DAY, STEPS_PER_HOUR, stack_history
from thesislib.planning import MPPISettings, mppi

TARGET = torch.tensor([[0.4, -0.6], [0.1, 0.2], [-0.3, 0.5]])  # H x a


def _score(U):
    return -((U - TARGET) ** 2).sum((1, 2))


@pytest.mark.parametrize("settings", [
    MPPISettings(iterations=8, candidates=256, tau=10.0),  # classic: every sample, fixed spread
    MPPISettings(iterations=8, candidates=256, tau=2.0, elites=12, standardise=True, momentum=0.1, refit_std=True,
                 min_std=0.01, keep_mean=True),  # PEARL's
], ids=["classic", "pearl"])
def test_mppi_finds_the_optimum_of_a_quadratic(settings):
    gen = torch.Generator().manual_seed(0)
    mean = torch.zeros(3, 2)
    for _ in range(6):  # warm-started replanning, as in MPC
        mean, std = mppi(_score, mean, 0.2, settings, gen=gen)
    np.testing.assert_allclose(mean.numpy(), TARGET.numpy(), atol=0.05)
    assert std.shape == mean.shape


def test_one_classic_iteration_is_the_softmax_weighted_mean():
    gen = torch.Generator().manual_seed(1)
    noise = torch.randn(5, 4, generator=torch.Generator().manual_seed(1))
    mean0 = torch.zeros(4)
    U = (mean0 + 0.5 * noise).clamp(-1, 1)
    score = lambda U: -(U ** 2).sum(1)  # noqa: E731
    w = torch.softmax(2.0 * (score(U) - score(U).max()), 0)
    mean, std = mppi(score, mean0, 0.5, MPPISettings(iterations=1, candidates=5, tau=2.0), gen=gen)
    torch.testing.assert_close(mean, (w[:, None] * U).sum(0))
    torch.testing.assert_close(std, torch.full((4,), 0.5))  # a fixed spread without refit_std


def test_elites_momentum_and_the_kept_mean():
    """With one elite-pair, momentum 0.5 and the mean kept: the mean moves halfway to the
    weighted elites, and a perfect current mean is never lost."""
    target = torch.tensor([0.3, -0.2])
    score = lambda U: -((U - target) ** 2).sum(1)  # noqa: E731
    s = MPPISettings(iterations=1, candidates=50, tau=1.0, elites=2, momentum=0.5, keep_mean=True)
    mean, _ = mppi(score, target.clone(), 0.5, s, gen=torch.Generator().manual_seed(0))
    assert float(((mean - target) ** 2).sum()) < 0.01, "the kept mean is an elite: it pulls the update to itself"
    far = torch.tensor([-1.0, 1.0])
    moved, _ = mppi(score, far, 0.05, s, gen=torch.Generator().manual_seed(0))
    step = moved - far
    assert float(step.abs().max()) < 0.05, "momentum 0.5 halves a step that the small spread bounds"


def test_bad_settings_are_clear_errors():
    with pytest.raises(ValueError, match="elites must lie in"):
        MPPISettings(iterations=1, candidates=4, elites=8)
    with pytest.raises(ValueError, match="momentum must lie in"):
        MPPISettings(iterations=1, candidates=4, momentum=1.0)
    with pytest.raises(ValueError, match="iterations >= 1 and candidates >= 2"):
        MPPISettings(iterations=0, candidates=4)


def test_stack_history_is_newest_first_and_repeats_the_oldest():
    o = [np.full(2, k, np.float32) for k in range(4)]
    np.testing.assert_array_equal(stack_history(o[:1], 2), [0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(stack_history(o[:2], 2), [1, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(stack_history(o, 2), [3, 3, 2, 2, 1, 1])
    np.testing.assert_array_equal(stack_history(o, 0), [3, 3])
    assert stack_history(o, 2).dtype == np.float32
    with pytest.raises(ValueError, match="at least the current observation"):
        stack_history([], 2)


def test_one_control_step_constant():
    import thesislib.envs.buildings.energym as E
    import thesislib.envs.buildings.office as O
    import thesislib.experiments.ch05_runs as R

    assert (CONTROL_STEP_MINUTES, STEPS_PER_HOUR, STEPS_PER_DAY) == (10, 6, 144)
    assert E.STEPS_PER_HOUR is O.STEPS_PER_HOUR is R.STEPS_PER_HOUR is STEPS_PER_HOUR


def test_pearl_reads_activation_and_discount():
    from thesislib.agents import pearl as P
    from thesislib.presets import PEARLConfig

    cfg = PEARLConfig(horizon_minutes=30, history=0, epochs=1, candidates=4, particles=2, mppi_iterations=1,
                      layers=2, width=8, ensemble=2, system_id_minutes=10, activation="relu", discount=0.5)
    agent = P.PEARL(2, 1, lambda s, a: s.sum(-1), cfg, seed=0)
    assert isinstance(agent.model.act, torch.nn.ReLU)
    assert agent.planner.cfg.discount == 0.5
    # a constant reward of 1 per step over a 3-step horizon: 1 + 0.5 + 0.25
    G = agent.planner.rollout(lambda s, a: s, lambda s, a: torch.ones(s.shape[:2]), torch.zeros(2),
                              torch.zeros(4, 3, 1))
    torch.testing.assert_close(G, torch.full((4, 2), 1.75))
