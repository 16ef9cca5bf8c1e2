import dataclasses

import pytest

from thesislib.agents.pearl import PEARLConfig
from thesislib.presets import PRESET_NAMES, UnknownPresetError, get_preset


def test_four_presets_exist():
    assert PRESET_NAMES == ("smoke", "default", "long", "full")
    for name in PRESET_NAMES:
        assert get_preset(name).name == name


def test_unknown_preset_lists_valid_names():
    with pytest.raises(UnknownPresetError, match="valid presets are: smoke, default, long, full"):
        get_preset("huge")


def test_presets_are_frozen():
    p = get_preset("default")
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.name = "x"
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.fb.d = 3


def test_full_carries_thesis_hyperparameters():
    """Appendix C tables: FB/USF, CQL/TD3/GC-IQL, PEARL, PPO, SAC."""
    full = get_preset("full")
    fb = full.fb
    assert (fb.d, fb.d_maze) == (50, 100)
    assert fb.forward_hidden == (1024, 1024) and fb.backward_hidden == (256, 256, 256)
    assert fb.preprocessor_hidden == (1024, 1024)
    assert (fb.batch_size, fb.lr, fb.learning_steps) == (512, 1e-4, 1_000_000)
    assert (fb.discount, fb.discount_maze, fb.polyak) == (0.98, 0.99, 0.01)
    assert (fb.policy_noise_std, fb.policy_noise_clip) == (0.2, 0.3)
    assert (fb.z_inference_labels, fb.z_mix_ratio) == (10_000, 0.5)
    # Appendix G's 12 samples per state (6 uniform, 2 + 2 policy, 2 data copies): N = 2 (SPEC)
    assert (fb.conservative_budget, fb.conservative_budget_d4rl, fb.ood_action_samples) == (50, 45, 2)
    assert fb.penalty_samples == "reference"
    assert (fb.memory_embed, fb.gru_hidden, fb.context_length) == (512, 512, 32)
    off = full.offline
    assert (off.batch_size, off.lr, off.cql_alpha, off.iql_expectile) == (1024, 1e-4, 0.01, 0.7)
    pearl = full.buildings.pearl
    assert (pearl.horizon_minutes, pearl.candidates, pearl.particles, pearl.mppi_iterations) == (300, 25, 10, 5)
    assert (pearl.ensemble, pearl.width, pearl.layers, pearl.system_id_minutes) == (5, 200, 5, 180)
    assert full.buildings.ppo.gae_lambda == 0.95 and full.buildings.sac.polyak == 0.005
    assert full.buildings.simulated_days == 365 and full.buildings.runs == 3
    assert len(full.seeds) == 5


def test_sizes_grow_from_smoke_to_full():
    s, d, f = (get_preset(n) for n in ("smoke", "default", "full"))
    for field in ("control_steps", "td3_steps", "fb_steps", "offline_steps", "memory_updates"):
        assert getattr(s.background, field) < getattr(d.background, field) <= getattr(f.background, field)
    assert s.fb.learning_steps < d.fb.learning_steps < f.fb.learning_steps
    from thesislib.experiments.ch04 import fb_config

    steps = [fb_config(get_preset(n)).learning_steps for n in ("default", "long", "full")]
    assert steps == sorted(steps) and len(set(steps)) == 3


def test_long_is_default_with_walker_trained_longer():
    """`long` changes only what it says: walker's updates in Chapters 3-4 and Chapter 5's
    period, system-ID curve and PEARL's particles; every maze run is `default`'s own (the same
    runs, shared in the cache)."""
    from thesislib.experiments import ch03, ch04

    d, long = get_preset("default"), get_preset("long")
    assert long.conservative.domain_budgets == (("walker", 30_000, 3_000),)
    assert (long.partial.fb.learning_steps, long.partial.fb.eval_every) == (30_000, 3_000)
    assert long.buildings.runs == d.buildings.runs == 5
    assert (long.buildings.system_id_hours, d.buildings.system_id_hours) == ((0, 3, 6, 12, 24, 48, 72), (0, 3, 6, 12, 24))
    assert (long.buildings.simulated_days, d.buildings.simulated_days) == (10, 4)
    assert long.buildings.decomposition_runs == d.buildings.decomposition_runs == 3
    assert dataclasses.replace(long.buildings, system_id_hours=d.buildings.system_id_hours, system_id_runs=3,
                               simulated_days=4,
                               pearl=dataclasses.replace(long.buildings.pearl, particles=5)) == d.buildings
    assert dataclasses.replace(long.conservative, domain_budgets=()) == d.conservative
    src = {dom: ch03.DataSource(dom, "rnd", "/nowhere", "tag", 100_000, True) for dom in ("walker", "point_mass_maze")}
    maze_d = ch03.make_runs(d, "vcfb", src["point_mass_maze"], transitions=100_000, device="cpu")
    maze_l = ch03.make_runs(long, "vcfb", src["point_mass_maze"], transitions=100_000, device="cpu")
    assert maze_d == maze_l
    [walker] = ch03.make_runs(long, "mcfb", src["walker"], transitions=100_000, device="cpu")
    assert (walker.steps, walker.config.learning_steps, walker.eval_every) == (30_000, 30_000, 3_000)
    cql = ch03.make_runs(long, "cql", src["walker"], transitions=100_000, device="cpu")
    assert {(r.steps, r.config.learning_steps, r.eval_every) for r in cql} == {(30_000, 30_000, 3_000)}
    assert ch04.fb_config(long).learning_steps == 30_000


def test_a_domain_budget_must_evaluate_within_its_steps():
    from thesislib.experiments.ch03 import ConservativeConfig

    with pytest.raises(ValueError, match="walker needs 0 < eval_every <= learning steps, not 5000 and 100"):
        ConservativeConfig(domain_budgets=(("walker", 100, 5_000),))


def test_pearl_plans_on_the_compiled_engine_at_default_long_and_full_and_eagerly_at_smoke():
    for name in ("default", "long", "full"):
        assert get_preset(name).buildings.pearl.engine == "compiled", name
    assert get_preset("smoke").buildings.pearl.engine == "eager"


def test_pearl_plans_with_one_particle_per_member_at_default_and_the_thesis_s_ten_at_long_and_full():
    """`default` halves PEARL's particles to fit Chapter 5 in 90 minutes; `long` and `full`
    keep Appendix C's M = 10, and every other planner size is Appendix C's at all three."""
    thesis = PEARLConfig()
    assert thesis.particles == 10
    for name, particles in (("default", 5), ("long", 10), ("full", 10)):
        pearl = get_preset(name).buildings.pearl
        assert pearl.particles == particles, name
        assert pearl.particles % pearl.ensemble == 0, name
        assert (pearl.candidates, pearl.mppi_iterations, pearl.horizon_minutes) == (25, 5, 300), name
