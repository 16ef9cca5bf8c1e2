"""Jaco reaching (thesis Appendix A, "Jaco"; SPEC "Custom tasks").

Built on dm_control's manipulation suite: the Kinova Jaco arm and hand on the standard
arena, a Duplo brick as the target at (+-0.09, +-0.09, 0.001), the hand's tool-centre
point starting uniformly in [-0.2, 0.2]^2 x [0.02, 0.4] pointing down, reward
``tolerance(|tcp - target|, bounds=(0, 0.05), margin=0.05)`` (gaussian), 10 s at a 0.04 s
control step = 250 steps. Features are the manipulation suite's "perfect features"
(arm joint angles/velocities, hand, target pose). Note: the public zero-shot-rl code
scores ``reach_top_right`` with the bottom-right target; here each task uses its own.
"""

from __future__ import annotations

from dm_control import composer
from dm_control.composer import initializers
from dm_control.composer.variation import distributions
from dm_control.entities import props
from dm_control.manipulation.shared import arenas, constants, observations, robots, workspaces
from dm_control.utils import rewards

TARGET_RADIUS = 0.05  # hand-target distance within which reaching earns full reward
TIME_LIMIT = 10.0
PROP_Z = 0.001  # props start just above the table so that they settle onto it
TARGETS = {"reach_top_left": (-0.09, 0.09), "reach_top_right": (0.09, 0.09),
           "reach_bottom_left": (-0.09, -0.09), "reach_bottom_right": (0.09, -0.09)}
TCP_BOX = workspaces.BoundingBox(lower=(-0.2, -0.2, 0.02), upper=(0.2, 0.2, 0.4))


class JacoReach(composer.Task):
    def __init__(self, target_xy: tuple[float, float]):
        obs = observations.PERFECT_FEATURES
        self._arena = arenas.Standard()
        self._arm = robots.make_arm(obs_settings=obs)
        self._hand = robots.make_hand(obs_settings=obs)
        self._arm.attach(self._hand)
        self._arena.attach_offset(self._arm, offset=robots.ARM_OFFSET)
        self.control_timestep = constants.CONTROL_TIMESTEP
        self._tcp_init = initializers.ToolCenterPointInitializer(
            self._hand, self._arm, position=distributions.Uniform(*TCP_BOX),
            quaternion=workspaces.DOWN_QUATERNION)
        self._prop = props.Duplo(observable_options=observations.make_options(
            obs, observations.FREEPROP_OBSERVABLES))
        self._target = self._arena.add_free_entity(self._prop)
        x, y = target_xy
        self._placer = initializers.PropPlacer(
            props=[self._prop], position=distributions.Uniform((x, y, PROP_Z), (x, y, PROP_Z)),
            quaternion=workspaces.uniform_z_rotation, settle_physics=True)

    @property
    def root_entity(self):
        return self._arena

    def get_reward(self, physics) -> float:
        hand = physics.bind(self._hand.tool_center_point).xpos
        target = physics.bind(self._target).xpos
        import numpy as np

        return float(rewards.tolerance(np.linalg.norm(hand - target), bounds=(0, TARGET_RADIUS),
                                       margin=TARGET_RADIUS))

    def initialize_episode(self, physics, random_state):
        self._hand.set_grasp(physics, close_factors=random_state.uniform())
        self._tcp_init(physics, random_state)
        self._placer(physics, random_state)


def jaco(task: str, random=None, environment_kwargs=None) -> composer.Environment:
    return composer.Environment(JacoReach(TARGETS[task]), time_limit=TIME_LIMIT, random_state=random,
                                strip_singleton_obs_buffer_dim=True, **(environment_kwargs or {}))
