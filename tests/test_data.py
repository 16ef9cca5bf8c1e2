"""Datasets: ExORL round trip, corrupt files, relabelling, sampling, collection."""

import numpy as np
import pytest

from thesislib import envs
from thesislib.data import DatasetError, OfflineDataset
from thesislib.data import collect as C
from thesislib.data import exorl
from thesislib.data.relabel import relabel


def toy_dataset():
    """Two episodes (T = 3 and 2) whose observation is the row index."""
    rows = 4 + 3
    obs = np.arange(rows, dtype=np.float32)[:, None].repeat(2, 1)
    return OfflineDataset(observation=obs, action=obs[:, :1] * 10, physics=obs.astype(np.float64),
                          discount=np.ones(rows), episode_start=[0, 4], reward=obs[:, 0] / 10, name="toy")


def test_transitions_pair_consecutive_rows_within_episodes():
    d = toy_dataset()
    assert len(d) == 5 and d.num_episodes == 2
    assert d.transitions.tolist() == [1, 2, 3, 5, 6]
    b = d.sample(200, np.random.default_rng(0), future_gamma=0.9)
    np.testing.assert_array_equal(b.next_obs[:, 0], b.obs[:, 0] + 1)
    np.testing.assert_array_equal(b.action[:, 0], 10 * b.next_obs[:, 0])
    assert set(b.obs[:, 0]) <= {0, 1, 2, 4, 5}, "no transition crosses an episode boundary"
    # future states lie in the same episode, at or after the next state
    same_episode = (b.future_obs[:, 0] >= 4) == (b.next_obs[:, 0] >= 4)
    assert same_episode.all() and (b.future_obs[:, 0] >= b.next_obs[:, 0]).all()


def test_windows_are_zero_padded_before_the_episode_start():
    d = toy_dataset()
    obs, act, mask, batch = d.sample_windows(100, 3, np.random.default_rng(1))
    for o, a, m, nxt in zip(obs, act, mask, batch.next_obs[:, 0]):
        r = int(nxt)
        start = 0 if r < 4 else 4
        expect_rows = [x for x in (r - 2, r - 1, r)]
        for k, row in enumerate(expect_rows):
            if row > start:
                assert m[k] and o[k, 0] == row - 1 and a[k, 0] == 10 * row
            else:
                assert not m[k] and o[k, 0] == 0 and a[k, 0] == 0


def test_subsample_is_fixed_and_identical_across_calls():
    d = OfflineDataset(observation=np.zeros((1001, 1)), action=np.zeros((1001, 1)), physics=np.zeros((1001, 1)),
                       discount=np.ones(1001), episode_start=[0])
    a, b = d.subsample(100), d.subsample(100)
    np.testing.assert_array_equal(a.transitions, b.transitions)
    assert len(a) == 100 and not np.array_equal(a.transitions, d.subsample(100, seed=1).transitions)
    with pytest.raises(DatasetError, match="cannot sub-sample"):
        d.subsample(5000)


def test_inconsistent_arrays_raise():
    with pytest.raises(DatasetError, match="rows"):
        OfflineDataset(observation=np.zeros((5, 2)), action=np.zeros((4, 1)), physics=np.zeros((5, 1)),
                       discount=np.ones(5), episode_start=[0])
    with pytest.raises(DatasetError, match="start at row 0"):
        OfflineDataset(observation=np.zeros((5, 2)), action=np.zeros((5, 1)), physics=np.zeros((5, 1)),
                       discount=np.ones(5), episode_start=[1])


@pytest.fixture(scope="module")
def maze_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("exorl")
    C.collect("point_mass_maze_reach_top_left", 3, root, seed=0, progress=False)
    return root


def test_exorl_round_trip(maze_root):
    files = exorl.episode_files(maze_root, "point_mass_maze", "random")
    assert len(files) == 3 and all(f.name.endswith("_1000.npz") for f in files)
    with np.load(files[0], allow_pickle=False) as f:
        assert set(f.files) == set(exorl.KEYS) and f["observation"].shape == (1001, 4)
        assert np.all(f["action"][0] == 0), "row 0 is a dummy"
        raw = {k: f[k] for k in f.files}
    d = exorl.load("point_mass_maze", "random", root=maze_root)
    assert len(d) == 3000 and d.num_episodes == 3 and d.obs_dim == 4 and d.action_dim == 2
    np.testing.assert_array_equal(d.observation[:1001], raw["observation"])
    np.testing.assert_array_equal(d.physics[:1001], raw["physics"])
    # the stored physics state reproduces the stored observation
    env = envs.make("point_mass_maze_reach_top_left")
    with env.physics.reset_context():
        env.physics.set_state(d.physics[500])
    np.testing.assert_allclose(np.r_[env.physics.position(), env.physics.velocity()], d.observation[500], atol=1e-6)


def test_collection_resumes(maze_root, tmp_path):
    folder = exorl.buffer_dir(tmp_path, "point_mass_maze", "random")
    folder.mkdir(parents=True)
    first = C.collect("point_mass_maze_reach_top_left", 1, tmp_path, seed=0, progress=False)
    info = C.collect("point_mass_maze_reach_top_left", 3, tmp_path, seed=0, progress=False)
    assert first["new_episodes"] == 1 and info["new_episodes"] == 2 and info["steps_per_second"] > 0
    a = exorl.load("point_mass_maze", "random", root=tmp_path)
    b = exorl.load("point_mass_maze", "random", root=maze_root)
    np.testing.assert_array_equal(a.observation, b.observation)
    with pytest.raises(ValueError, match="unknown collection agent"):
        C.collect("point_mass_maze_reach_top_left", 1, tmp_path, agent="apt")


def _copy(src, dst_root, mutate=None, raw_bytes=None):
    folder = exorl.buffer_dir(dst_root, "point_mass_maze", "random")
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / src.name
    if raw_bytes is not None:
        target.write_bytes(raw_bytes)
        return target
    with np.load(src, allow_pickle=False) as f:
        ep = {k: f[k] for k in f.files}
    mutate(ep)
    np.savez(target, **ep)
    return target


@pytest.mark.parametrize("case, message", [
    ("truncated", "unreadable or truncated"),
    ("missing_key", "missing key"),
    ("rows", "disagree on the number of rows"),
    ("nan", "NaN"),
    ("length_name", "file name says"),
    ("pickle", "unreadable or truncated"),
])
def test_corrupt_files_fail_clearly_naming_the_file(maze_root, tmp_path, case, message):
    src = exorl.episode_files(maze_root, "point_mass_maze", "random")[0]
    if case == "truncated":
        bad = _copy(src, tmp_path, raw_bytes=src.read_bytes()[: src.stat().st_size // 2])
    elif case == "missing_key":
        bad = _copy(src, tmp_path, lambda ep: ep.pop("physics"))
    elif case == "rows":
        bad = _copy(src, tmp_path, lambda ep: ep.update(reward=ep["reward"][:-5]))
    elif case == "nan":
        bad = _copy(src, tmp_path, lambda ep: ep["observation"].__setitem__((3, 0), np.nan))
    elif case == "length_name":
        bad = _copy(src, tmp_path, lambda ep: [ep.update({k: v[:-1]}) for k, v in list(ep.items())])
    else:  # an object array can only be read with pickles, which are refused
        bad = _copy(src, tmp_path, lambda ep: ep.update(observation=np.array([{"a": 1}] * 1001, dtype=object)))
    with pytest.raises(DatasetError, match=message) as err:
        exorl.load("point_mass_maze", "random", root=tmp_path)
    assert bad.name in str(err.value)


def test_missing_folder_and_root(tmp_path, monkeypatch):
    with pytest.raises(DatasetError, match="does not exist"):
        exorl.load("walker", "rnd", root=tmp_path)
    monkeypatch.delenv(exorl.ROOT_ENV, raising=False)
    with pytest.raises(DatasetError, match=exorl.ROOT_ENV):
        exorl.load("walker", "rnd")
    monkeypatch.setenv(exorl.ROOT_ENV, str(tmp_path))
    with pytest.raises(DatasetError, match="does not exist"):
        exorl.load("walker", "rnd")


def test_mismatched_dimensions_between_episodes(maze_root, tmp_path):
    files = exorl.episode_files(maze_root, "point_mass_maze", "random")
    _copy(files[0], tmp_path, lambda ep: None)
    _copy(files[1], tmp_path, lambda ep: ep.update(observation=np.zeros((1001, 5), np.float32)))
    with pytest.raises(DatasetError, match=r"expected \(T\+1, 4\)"):
        exorl.load("point_mass_maze", "random", root=tmp_path)


def test_relabelled_rewards_equal_collection_rewards(tmp_path):
    # a policy that heads for the top-left goal earns non-zero (control-costed) rewards
    env = envs.make("point_mass_maze_reach_top_left", seed=0)
    goal = np.array(envs.tasks.MAZE_GOALS["reach_top_left"])

    def seek(obs, rng):
        return np.clip(5 * (goal - obs[:2]) - obs[2:] + 0.3 * rng.standard_normal(2), -1, 1)

    eps = [C.rollout_episode(env, seek, np.random.default_rng(i)) for i in range(2)]
    d = OfflineDataset.from_episodes(eps)
    assert d.reward.max() > 0.5
    np.testing.assert_allclose(relabel(d, "point_mass_maze_reach_top_left"), d.reward, atol=1e-6)
    # the reference behaviour (controls left at zero) drops the control cost
    ref = relabel(d, "point_mass_maze_reach_top_left", set_control=False)
    assert np.all(ref >= d.reward - 1e-6) and np.any(ref > d.reward + 1e-3)
    # a dataset relabelled for another task of the same domain
    other = relabel(d, "point_mass_maze_reach_bottom_right")
    assert other.max() < 1e-3
    with pytest.raises(ValueError, match="wrong domain"):
        relabel(d, "walker_walk")


def test_relabel_walker_matches_collection(tmp_path):
    C.collect("walker_run", 1, tmp_path, progress=False)
    d = exorl.load("walker", "random", root=tmp_path)
    np.testing.assert_allclose(relabel(d, "walker_run"), d.reward, atol=1e-6)
    flip = exorl.load("walker", "random", root=tmp_path, relabel_task="walker_flip")
    assert flip.reward.shape == d.reward.shape and not np.allclose(flip.reward, d.reward)


def _coverage(data, bins=20):
    hist, _, _ = np.histogram2d(data.observation[:, 0], data.observation[:, 1], bins=bins,
                                range=[[-0.3, 0.3], [-0.3, 0.3]])
    return (hist > 0).mean()


def _small(agent):
    from thesislib.data.explore import ExploreConfig

    # one environment, an update every 2 steps (URLB's rate): the resume tests below stop
    # after 1 or 2 episodes, which lines up with lock-step batches of one
    return ExploreConfig(agent=agent, hidden=64, batch_size=64, seed_steps=500, lr=1e-3, envs=1, update_every=2)


def test_rnd_covers_more_of_the_maze_than_random(tmp_path):
    import torch

    torch.set_num_threads(1)
    C.collect("point_mass_maze_reach_top_left", 4, tmp_path, agent="random", progress=False)
    C.collect("point_mass_maze_reach_top_left", 4, tmp_path, agent="rnd", explore=_small("rnd"), progress=False)
    random = exorl.load("point_mass_maze", "random", root=tmp_path)
    rnd = exorl.load("point_mass_maze", "rnd", root=tmp_path)
    assert len(random) == len(rnd) == 4000
    assert _coverage(rnd) > 1.5 * _coverage(random)


def test_learning_collection_resumes_identically(tmp_path):
    import torch

    torch.set_num_threads(1)
    cfg = _small("diayn")
    C.collect("point_mass_maze_reach_top_left", 3, tmp_path / "a", agent="diayn", explore=cfg, progress=False)
    C.collect("point_mass_maze_reach_top_left", 2, tmp_path / "b", agent="diayn", explore=cfg, progress=False,
              checkpoint_every=1)
    info = C.collect("point_mass_maze_reach_top_left", 3, tmp_path / "b", agent="diayn", explore=cfg,
                     progress=False)
    assert info["new_episodes"] == 1
    a = exorl.load("point_mass_maze", "diayn", root=tmp_path / "a")
    b = exorl.load("point_mass_maze", "diayn", root=tmp_path / "b")
    np.testing.assert_array_equal(a.observation, b.observation)
    np.testing.assert_array_equal(a.action, b.action)


def test_rnd_checkpoint_is_plain_and_resumes_identically(tmp_path):
    """RND's checkpoint (networks, optimisers, running statistics, buffer, generators)
    loads with ``torch.load(weights_only=True)``, and a resumed collection matches an
    uninterrupted one."""
    import torch

    torch.set_num_threads(1)
    cfg = _small("rnd")
    C.collect("point_mass_maze_reach_top_left", 2, tmp_path / "a", agent="rnd", explore=cfg, progress=False)
    C.collect("point_mass_maze_reach_top_left", 1, tmp_path / "b", agent="rnd", explore=cfg, progress=False)
    ckpt_file = exorl.buffer_dir(tmp_path / "b", "point_mass_maze", "rnd").parent / "agent_checkpoint.pt"
    ckpt = torch.load(ckpt_file, weights_only=True, map_location="cpu")
    assert set(ckpt["obs_rms"]) == {"mean", "var", "count"} and ckpt["obs_rms"]["count"] > 500
    info = C.collect("point_mass_maze_reach_top_left", 2, tmp_path / "b", agent="rnd", explore=cfg, progress=False)
    assert info["new_episodes"] == 1
    a = exorl.load("point_mass_maze", "rnd", root=tmp_path / "a")
    b = exorl.load("point_mass_maze", "rnd", root=tmp_path / "b")
    np.testing.assert_array_equal(a.observation, b.observation)
    np.testing.assert_array_equal(a.action, b.action)


def test_pomdp_views_route_partial_observations(maze_root):
    from thesislib.data import pomdp

    d = exorl.load("point_mass_maze", "random", root=maze_root)
    task = "point_mass_maze_reach_top_left"
    occl = pomdp.partial(d.observation, task, "occluded")
    np.testing.assert_array_equal(occl, d.observation[:, :2])  # position kept, velocity dropped
    noisy = pomdp.partial(d.observation, task, "noisy", noise_std=0.2)
    assert np.std(noisy - d.observation) == pytest.approx(0.2, rel=0.05)
    flick = pomdp.partial(d.observation, task, "flickering", flicker_prob=0.2)
    zero_rows = np.all(flick == 0, axis=1) & ~np.all(d.observation == 0, axis=1)
    assert zero_rows.mean() == pytest.approx(0.2, abs=0.03)
    fwd, bwd = pomdp.views(d, task, "noisy", route="forward")
    assert fwd is not d.observation and bwd is d.observation
    fwd, bwd = pomdp.views(d, task, "noisy", route="backward")
    assert fwd is d.observation and bwd is not d.observation
    fwd, bwd = pomdp.views(d, task, "noisy", route="all")
    np.testing.assert_array_equal(fwd, bwd)
    with pytest.raises(ValueError, match="unknown route"):
        pomdp.views(d, task, "noisy", route="policy")
    with pytest.raises(ValueError, match="columns"):
        pomdp.partial(d.observation, "walker_walk", "occluded")


def test_collect_cli(tmp_path):
    from thesislib.__main__ import main

    assert main(["collect", "--preset", "smoke", "--root", str(tmp_path), "--domains", "point_mass_maze",
                 "--agents", "random"]) == 0
    assert len(exorl.episode_files(tmp_path, "point_mass_maze", "random")) == 2
    assert main(["collect", "--domains", "humanoid"]) == 2


def test_collection_under_changed_dynamics(tmp_path):
    C.collect("walker_walk", 1, tmp_path, dynamics_scale=1.5, progress=False)
    C.collect("walker_walk", 1, tmp_path, progress=False)
    heavy = exorl.load("walker", "random_scale1.5", root=tmp_path)
    normal = exorl.load("walker", "random", root=tmp_path)
    assert heavy.num_episodes == normal.num_episodes == 1
    # same seeds and actions, heavier bodies: the trajectories part ways
    np.testing.assert_array_equal(heavy.action, normal.action)
    assert not np.allclose(heavy.observation[100:], normal.observation[100:])


def test_uniform_maze_data_cover_every_room_and_resume(tmp_path):
    """The control data of Chapter 3's overestimation (benchmarks/bench_fb_maze_coverage.py):
    every episode starts at rest at a free position, all four rooms are in the data, the
    ExORL loader reads them, and a second call keeps the first call's episodes."""
    from thesislib.data import exorl
    from thesislib.data.uniform_maze import ALGO, collect_uniform_maze, is_free
    from thesislib.experiments.ch03 import rooms_reached

    folder = collect_uniform_maze(tmp_path, episodes=24, steps=20, seed=3)
    first = sorted(folder.glob("*.npz"))
    before = {p.name: np.load(p)["observation"].copy() for p in first}
    data = exorl.load("point_mass_maze", ALGO, root=tmp_path)
    assert len(data) == 24 * 20 and data.obs_dim == 4 and data.action_dim == 2
    starts = np.stack([np.load(p)["observation"][0] for p in first])
    assert all(is_free(x, y) for x, y in starts[:, :2]) and np.allclose(starts[:, 2:], 0.0)
    assert sorted(rooms_reached(data.observation[:, :2])) == ["bottom_left", "bottom_right", "top_left", "top_right"]
    actions = data.action[data.transitions]
    assert actions.min() < -0.9 and actions.max() > 0.9, "uniform actions span the action box"
    collect_uniform_maze(tmp_path, episodes=30, steps=20, seed=3)
    after = sorted(folder.glob("*.npz"))
    assert len(after) == 30
    for p in first:
        np.testing.assert_array_equal(np.load(folder / p.name)["observation"], before[p.name])
    first[5].unlink()  # an episode depends only on the seed and its index: recollected exactly
    collect_uniform_maze(tmp_path, episodes=30, steps=20, seed=3)
    # its file name starts with the time it was written, so find it by index and length
    _, idx, length = first[5].stem.split("_")
    [again] = folder.glob(f"*_{idx}_{length}.npz")
    np.testing.assert_array_equal(np.load(again)["observation"], before[first[5].name])
    assert not is_free(0.0, 0.0) and not is_free(0.1, 0.0) and is_free(-0.15, 0.15)


def test_concentration_measures_how_much_data_piles_up_in_a_few_cells():
    from thesislib.data.coverage import concentration

    rng = np.random.default_rng(0)
    spread = rng.uniform(-0.3, 0.3, size=(200_000, 2))
    # uniform states: near 10 of 10,000 cells' worth (the top cells' counts sit a few
    # Poisson standard deviations above the mean of 20 states per cell)
    assert 10 / 100 ** 2 < concentration(spread) < 2 * 10 / 100 ** 2
    # half the data held at one point (a mass pinned against a wall): at least one half
    pinned = np.concatenate([spread, np.full((200_000, 2), [0.29, -0.29])])
    assert 0.5 <= concentration(pinned) < 0.51
    assert concentration(np.full((5, 2), 0.1)) == 1.0
    with pytest.raises(ValueError, match="no positions inside"):
        concentration(np.full((3, 2), 5.0))
