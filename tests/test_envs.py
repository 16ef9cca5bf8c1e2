"""ExORL/URLB environments: registry, rewards on hand-placed states, wrappers, dynamics."""

import numpy as np
import pytest

from thesislib import envs
from thesislib.envs.wrappers import flatten


def _random_steps(env, n, seed=0):
    rng = np.random.default_rng(seed)
    spec = env.action_spec()
    ts = env.reset()
    rewards, states = [], []
    for _ in range(n):
        ts = env.step(rng.uniform(spec.minimum, spec.maximum))
        rewards.append(ts.reward)
        states.append(env.physics.get_state().copy())
    return ts, np.array(rewards), np.array(states)


@pytest.mark.parametrize("name", envs.all_tasks())
def test_every_task_resets_steps_and_rewards_lie_in_unit_interval(name):
    env = envs.make(name, seed=0)
    ts, rewards, _ = _random_steps(env, 30)
    assert np.all((rewards >= 0) & (rewards <= 1)), name
    obs = flatten(ts.observation)
    assert obs.dtype == np.float32 and np.all(np.isfinite(obs))
    spec_dim = sum(int(np.prod(v.shape)) for v in env.observation_spec().values())
    assert obs.shape == (spec_dim,)


def test_registry_and_episode_lengths():
    reg = envs.registry()
    assert reg["walker"] == ("stand", "walk", "run", "flip")
    assert set(reg["quadruped"]) == {"stand", "walk", "run", "jump", "roll", "roll_fast", "escape"}
    assert reg["cheetah"] == ("walk", "run", "walk_backward", "run_backward")
    lengths = {"walker_walk": 1000, "quadruped_jump": 1000, "point_mass_maze_reach_top_left": 1000,
               "cheetah_run": 1000, "jaco_reach_bottom_left": 250}
    for name, T in lengths.items():
        env = envs.make(name)
        ts, steps = env.reset(), 0
        zero = np.zeros(env.action_spec().shape)
        while not ts.last():
            ts, steps = env.step(zero), steps + 1
        assert steps == T, name


def test_unknown_name_lists_close_matches():
    with pytest.raises(envs.UnknownTaskError, match="did you mean walker_walk"):
        envs.make("walker_wlak")
    with pytest.raises(envs.UnknownTaskError, match="Known tasks"):
        envs.make("humanoid_dance")
    with pytest.raises(envs.UnknownTaskError, match="did you mean walker_walk, .* or walker_run\\?"):
        envs.make("walker_wal")


def test_unknown_task_message_is_punctuated():
    """Each part of the message ends in punctuation, with or without suggestions."""
    with pytest.raises(envs.UnknownTaskError) as err:
        envs.make("hopper_hop")
    text = str(err.value)
    assert text.startswith("unknown task 'hopper_hop'. Known tasks: walker_stand, walker_walk, ")
    assert text.endswith(".")
    with pytest.raises(envs.UnknownTaskError) as err:
        envs.make("walker_wlak")
    assert str(err.value).startswith("unknown task 'walker_wlak'; did you mean walker_walk")
    assert "? Known tasks: " in str(err.value)
    with pytest.raises(envs.UnknownTaskError, match="did you mean jaco_reach_top_left"):
        envs.make("jaco_reach_top_lft")


def test_same_seed_same_trajectory():
    a = _random_steps(envs.make("quadruped_roll", seed=3), 20)[2]
    b = _random_steps(envs.make("quadruped_roll", seed=3), 20)[2]
    c = _random_steps(envs.make("quadruped_roll", seed=4), 20)[2]
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


# ------------------------------------------------------------ rewards on hand-placed states
def _reward_at(env, qpos=None, qvel=None, ctrl=None):
    env.reset()
    with env.physics.reset_context():
        if qpos is not None:
            env.physics.data.qpos[:] = qpos
        if qvel is not None:
            env.physics.data.qvel[:] = qvel
    if ctrl is not None:
        env.physics.data.ctrl[:] = ctrl
    return env.task.get_reward(env.physics)


def test_maze_reward_at_goal_and_far_away():
    for task, (gx, gy) in envs.tasks.MAZE_GOALS.items():
        env = envs.make(f"point_mass_maze_{task}")
        assert _reward_at(env, qpos=[gx, gy], ctrl=[0, 0]) == pytest.approx(1.0)
        # one margin (0.015 m) beyond the target radius the gaussian tolerance is 0.1
        assert _reward_at(env, qpos=[gx + 0.03, gy], ctrl=[0, 0]) == pytest.approx(0.1, rel=1e-3)
        assert _reward_at(env, qpos=[-gx, -gy], ctrl=[0, 0]) < 1e-6
        # control cost: full actuation keeps 4/5 of the reward
        assert _reward_at(env, qpos=[gx, gy], ctrl=[1, 1]) == pytest.approx(0.8)


def test_maze_start_distribution_and_walls():
    env = envs.make("point_mass_maze_reach_bottom_right", seed=0)
    starts = []
    for _ in range(50):
        env.reset()
        starts.append(env.physics.position())
    starts = np.array(starts)
    assert starts[:, 0].min() >= -0.29 and starts[:, 0].max() <= -0.15
    assert starts[:, 1].min() >= 0.15 and starts[:, 1].max() <= 0.29
    # pushing right from the top-left room: the inner wall (x in [-0.02, 0.02]) stops the mass
    env.reset()
    with env.physics.reset_context():
        env.physics.data.qpos[:] = [-0.1, 0.1]
    for _ in range(300):
        env.step([1.0, 0.0])
    assert env.physics.position()[0] < -0.02


def test_walker_stand_and_flip_rewards():
    env = envs.make("walker_stand")
    upright = _reward_at(env, qpos=np.zeros(9))
    fallen = _reward_at(env, qpos=np.r_[-1.1, 0, np.pi / 2, np.zeros(6)])
    assert upright > 0.95 and fallen < 0.5
    flip = envs.make("walker_flip")
    still = _reward_at(flip, qpos=np.zeros(9))
    spinning = _reward_at(flip, qpos=np.zeros(9), qvel=np.r_[0, 0, 40.0, np.zeros(6)])
    assert still == pytest.approx(upright / 6, rel=0.05)
    assert spinning > 3 * still


def test_cheetah_speed_rewards():
    run, back = envs.make("cheetah_run"), envs.make("cheetah_run_backward")
    fast = np.r_[10.0, np.zeros(8)]
    assert _reward_at(run, qvel=fast) == pytest.approx(1.0, abs=0.05)
    assert _reward_at(back, qvel=-fast) == pytest.approx(1.0, abs=0.05)
    assert _reward_at(run, qvel=-fast) == 0.0
    assert _reward_at(envs.make("cheetah_walk"), qvel=np.r_[1.0, np.zeros(8)]) == pytest.approx(0.5, abs=0.1)


def test_quadruped_upright_and_upside_down():
    env = envs.make("quadruped_stand")
    qpos = env.physics.data.qpos.copy() * 0
    qpos[2] = 0.6
    qpos[3] = 1.0  # identity quaternion: upright
    assert _reward_at(env, qpos=qpos) == pytest.approx(1.0)
    qpos[3:7] = [0, 1, 0, 0]  # rotated 180 degrees about x: upside down
    assert _reward_at(env, qpos=qpos) == pytest.approx(0.0, abs=1e-6)


# ------------------------------------------------------------------------------ wrappers
def test_wrappers_change_exactly_what_they_claim():
    full = envs.make("walker_walk", seed=1)
    noisy = envs.make("walker_walk", seed=1, observation="noisy", noise_std=0.2)
    flick = envs.make("walker_walk", seed=1, observation="flickering", flicker_prob=0.3)
    occl = envs.make("walker_walk", seed=1, observation="occluded")
    rng = np.random.default_rng(0)
    diffs, zeros = [], 0
    ts = [e.reset() for e in (full, noisy, flick, occl)]
    for t in range(400):
        a = rng.uniform(-1, 1, 6)
        ts = [e.step(a) for e in (full, noisy, flick, occl)]
        f, n, fl, oc = (flatten(x.observation) for x in ts)
        diffs.append(n - f)
        if np.all(fl == 0):
            zeros += 1
        else:
            np.testing.assert_array_equal(fl, f)
        assert list(ts[3].observation) == ["orientations", "height"]
        np.testing.assert_array_equal(oc, np.r_[ts[0].observation["orientations"], ts[0].observation["height"]].astype(np.float32))
        assert [x.reward for x in ts[1:]] == [ts[0].reward] * 3, "wrappers leave the MDP alone"
    diffs = np.array(diffs)
    assert np.std(diffs) == pytest.approx(0.2, rel=0.05) and abs(np.mean(diffs)) < 0.01
    assert zeros / 400 == pytest.approx(0.3, abs=0.06)
    assert envs.make("walker_walk", observation="occluded").observation_spec().keys() == {"orientations", "height"}
    with pytest.raises(ValueError, match="unknown observation kind"):
        envs.make("walker_walk", observation="blurry")


def test_wrapper_noise_is_seeded():
    a = [flatten(envs.make("cheetah_run", seed=5, observation="noisy").reset().observation) for _ in range(2)]
    np.testing.assert_array_equal(a[0], a[1])


# ------------------------------------------------------------------------------ dynamics
def test_dynamics_scaling_changes_masses_and_damping_only():
    base = envs.make("walker_walk").physics.model
    scaled = envs.make("walker_walk", dynamics_scale=1.5).physics.model
    np.testing.assert_allclose(scaled.body_mass, 1.5 * base.body_mass)
    np.testing.assert_allclose(scaled.dof_damping, 1.5 * base.dof_damping)
    for field in ("body_inertia", "body_pos", "geom_size", "geom_friction", "actuator_gear", "jnt_range",
                  "dof_armature", "opt.timestep"):
        obj_b, obj_s = base, scaled
        for part in field.split("."):
            obj_b, obj_s = getattr(obj_b, part), getattr(obj_s, part)
        np.testing.assert_array_equal(obj_s, obj_b, err_msg=field)
    a = _random_steps(envs.make("walker_walk", seed=0), 50)[2]
    b = _random_steps(envs.make("walker_walk", seed=0, dynamics_scale=2.0), 50)[2]
    assert not np.allclose(a, b), "heavier bodies move differently"
    with pytest.raises(ValueError, match="positive"):
        envs.make("walker_walk", dynamics_scale=0)


# ------------------------------------------------------------------------- gym + render
def test_gym_adapter():
    env = envs.gym_env("point_mass_maze_reach_top_right", seed=0)
    obs, info = env.reset(seed=3)
    assert obs.shape == (4,) and obs.dtype == np.float32 and info["physics"].shape == (4,)
    obs2, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs, obs2)
    out = env.step(np.zeros(2))
    assert len(out) == 5 and out[2] is False
    steps = 1
    while not out[3]:
        out = env.step(env.action_space.sample())
        steps += 1
    assert steps == 1000
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))


def test_headless_rendering():
    env = envs.make("walker_walk")
    env.reset()
    frame = env.physics.render(height=48, width=64, camera_id=0)
    assert frame.shape == (48, 64, 3) and frame.std() > 0


def test_jaco_reward_at_and_away_from_the_target():
    env = envs.make("jaco_reach_top_right", seed=0)
    env.reset()
    task, physics = env.task, env.physics
    target = physics.bind(task._target).xpos.copy()
    np.testing.assert_allclose(target[:2], (0.09, 0.09), atol=0.02)
    tcp = physics.bind(task._hand.tool_center_point).xpos
    d = np.linalg.norm(tcp - target)
    expected = 1.0 if d <= 0.05 else np.exp(np.log(0.1) * ((d - 0.05) / 0.05) ** 2)
    assert task.get_reward(physics) == pytest.approx(expected, rel=1e-6)
    # arm joints (6 x sin/cos, torques, velocities), hand joints and pinch site; no target
    assert sum(int(np.prod(v.shape)) for v in env.observation_spec().values()) == 42
    # each task scores its own target (the reference code's top-right bug is not reproduced)
    targets = {}
    for t in envs.registry()["jaco"]:
        e = envs.make(f"jaco_{t}", seed=0)
        e.reset()
        targets[t] = np.round(e.physics.bind(e.task._target).xpos[:2], 2)
    assert len({tuple(v) for v in targets.values()}) == 4


@pytest.mark.parametrize("task", ["reach_top_left", "reach_top_right", "reach_bottom_left", "reach_bottom_right"])
def test_jaco_matches_the_reference_site_task(task):
    """URLB/ExORL's reach tasks use a fixed target *site* (dm_control's reach with
    use_site=True and the site workspace), not a Duplo prop: 9 position and 9 velocity
    coordinates (no free joint the hand could push), the same arm and hand observables
    (ExORL's task does not observe its fixed target: the observable is commented out
    there), and the same physics step for step as dm_control's ``reach_site_features``."""
    import warnings

    from dm_control import manipulation
    from dm_control.mujoco.wrapper.mjbindings import enums

    from thesislib.envs.jaco import TARGETS, TCP_BOX

    ours = envs.make(f"jaco_{task}", seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        ref = manipulation.load("reach_site_features", seed=0)
    model = ours.physics.model
    assert (model.nq, model.nv, model.nu) == (9, 9, 9)
    assert set(model.jnt_type) == {enums.mjtJoint.mjJNT_HINGE}, "no free joint: there is no prop"
    assert (ref.physics.model.nq, ref.physics.model.nv) == (model.nq, model.nv)
    ours_spec = {k: v.shape for k, v in ours.observation_spec().items()}
    ref_spec = {k: v.shape[1:] for k, v in ref.observation_spec().items()}  # the reference keeps a buffer dim
    assert ref_spec.pop("target_position") == (3,)
    assert ours_spec == ref_spec and sum(int(np.prod(v)) for v in ours_spec.values()) == 42
    assert ours.control_timestep() == ref.control_timestep() == 0.04
    # the target sits at its corner, at every reset, and is what the reward measures
    for _ in range(3):
        ts = ours.reset()
        target = ours.physics.bind(ours.task._target).xpos
        np.testing.assert_allclose(target, (*TARGETS[task], 0.001), atol=1e-12)
        assert "target_position" not in ts.observation
        tcp = ours.physics.bind(ours.task._hand.tool_center_point).xpos
        assert np.all(tcp >= np.array(TCP_BOX.lower) - 1e-3) and np.all(tcp <= np.array(TCP_BOX.upper) + 1e-3)
    # same state and actions -> the same trajectory as the reference task
    ref.reset()
    with ours.physics.reset_context():
        ours.physics.data.qpos[:] = ref.physics.data.qpos
        ours.physics.data.qvel[:] = ref.physics.data.qvel
    rng = np.random.default_rng(1)
    spec = ours.action_spec()
    for _ in range(40):
        a = rng.uniform(spec.minimum, spec.maximum)
        ref.step(a)
        ours.step(a)
        np.testing.assert_array_equal(ours.physics.get_state(), ref.physics.get_state())
