"""The lock-step RND/DIAYN collector: several environments stepped together, one batched
actor call per step, one update every ``update_every`` environment steps."""

import numpy as np
import pytest
import torch

from thesislib.data import collect as C
from thesislib.data import exorl
from thesislib.data.explore import ExploreConfig
from thesislib.data.relabel import relabel

TASK = "point_mass_maze_reach_top_left"


@pytest.fixture(autouse=True)
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _cfg(agent="rnd", **kw):
    # few updates (seed steps cover most of the run): the tests check the plumbing
    return ExploreConfig(agent=agent, hidden=32, batch_size=32, lr=1e-3,
                         **({"seed_steps": 1_500, "envs": 2, "update_every": 8} | kw))


def test_lockstep_episodes_are_valid_exorl_episodes(tmp_path):
    info = C.collect(TASK, 3, tmp_path, agent="rnd", explore=_cfg(envs=3), progress=False)
    assert info["new_episodes"] == 3 and info["steps"] == 3000
    files = exorl.episode_files(tmp_path, "point_mass_maze", "rnd")
    assert [int(p.name.split("_")[1]) for p in files] == [0, 1, 2]
    for p in files:
        ep = exorl.read_episode(p, obs_dim=4, action_dim=2)
        assert ep["physics"].shape == (1001, 4) and ep["physics"].dtype == np.float64
        assert not ep["action"][0].any() and np.abs(ep["action"]).max() <= 1
        # the first observation is the reset state written in the physics row
        np.testing.assert_allclose(ep["observation"][0], ep["physics"][0], atol=1e-6)
    data = exorl.load("point_mass_maze", "rnd", root=tmp_path)
    assert len(data) == 3000
    # each environment runs its own episode (its own reset seed), not copies of one
    starts = data.observation[data.episode_start]
    assert len({tuple(s) for s in starts.round(6)}) == 3
    # the stored rewards are the environment's: the physics states relabel to them
    np.testing.assert_allclose(relabel(data, TASK), data.reward, atol=1e-6)


def test_lockstep_is_deterministic_for_a_seed(tmp_path):
    cfg = _cfg("diayn")
    for root in ("a", "b"):
        C.collect(TASK, 2, tmp_path / root, agent="diayn", explore=cfg, progress=False)
    C.collect(TASK, 2, tmp_path / "c", agent="diayn", explore=cfg, seed=1, progress=False)
    a, b, c = (exorl.load("point_mass_maze", "diayn", root=tmp_path / r) for r in "abc")
    for k in ("observation", "action", "reward", "physics"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert not np.array_equal(a.action, c.action)


def test_lockstep_resumes_keeping_the_first_episodes(tmp_path):
    cfg = _cfg()
    C.collect(TASK, 2, tmp_path / "b", agent="rnd", explore=cfg, progress=False)
    folder = exorl.buffer_dir(tmp_path / "b", "point_mass_maze", "rnd")
    kept = sorted(folder.glob("*.npz"))
    before = {p.name: p.read_bytes() for p in kept}
    info = C.collect(TASK, 4, tmp_path / "b", agent="rnd", explore=cfg, progress=False)
    assert info["new_episodes"] == 2 and info["steps"] == 2000
    assert all(p.read_bytes() == before[p.name] for p in kept)
    assert len(list(folder.glob("*.npz"))) == 4
    # the second call continued the agent from its checkpoint (steps counted over both calls)
    assert torch.load(folder.parent / "agent_checkpoint.pt", weights_only=True)["steps"] == 4000
    # asking for fewer episodes than are there does nothing and deletes nothing
    info = C.collect(TASK, 3, tmp_path / "b", agent="rnd", explore=cfg, progress=False)
    assert info["new_episodes"] == 0 and len(list(folder.glob("*.npz"))) == 4


def test_lockstep_updates_once_every_k_environment_steps(tmp_path, monkeypatch):
    from thesislib.data import explore

    calls = []
    real = explore.Explorer.update
    monkeypatch.setattr(explore.Explorer, "update", lambda self, *a: calls.append(1) or real(self, *a))
    C.collect(TASK, 3, tmp_path, agent="rnd", explore=_cfg(envs=3, update_every=6), progress=False)
    # 3 x 1000 environment steps; updates at the multiples of 6 from step 1500 on
    assert len(calls) == 3000 // 6 - 1499 // 6


def test_episodes_without_a_checkpoint_are_kept_and_counted(tmp_path):
    C.collect(TASK, 2, tmp_path, agent="rnd", explore=_cfg(seed_steps=10_000), progress=False)
    folder = exorl.buffer_dir(tmp_path, "point_mass_maze", "rnd")
    (folder.parent / "agent_checkpoint.pt").unlink()
    names = sorted(p.name for p in folder.glob("*.npz"))
    assert C.collect(TASK, 2, tmp_path, agent="rnd", explore=_cfg(), progress=False)["new_episodes"] == 0
    with pytest.raises(ValueError, match="no agent checkpoint"):
        C.collect(TASK, 3, tmp_path, agent="rnd", explore=_cfg(), progress=False)
    assert sorted(p.name for p in folder.glob("*.npz")) == names
