"""Jaco reaching (thesis Appendix A, "Jaco"; SPEC "Custom tasks").

The URLB/ExORL reach tasks, rebuilt on dm_control's manipulation suite: the Kinova Jaco
arm and hand on the standard arena, the target a fixed *site* (dm_control's
``use_site=True`` variant of its reach task, with the site workspace) at
(+-0.09, +-0.09, 0.001) — not a Duplo prop: a prop would add a free joint (7 position and
6 velocity coordinates) and a body the hand can knock over, so the model has exactly the
arm's 6 and the hand's 3 joints (9 position, 9 velocity coordinates). The hand's
tool-centre point starts uniformly in [-0.2, 0.2]^2 x [0.02, 0.4] pointing down (the site
workspace's box), reward ``tolerance(|tcp - target|, bounds=(0, 0.05), margin=0.05)``
(gaussian), 10 s at a 0.04 s control step = 250 steps.

Observations: the manipulation suite's "perfect features" of the arm and hand only, 42
numbers (arm joint sin/cos, torques and velocities; hand joints, pinch-site position and
orientation). As in ExORL's and the thesis code's task, the target's position is not
observed: it is fixed per task, and one dataset serves all four tasks, so it would leak
the task into the state. (The thesis's appendix says 55: URLB's original jaco.py used
the Duplo prop, whose 13 pose and velocity features make 42 + 13.) Note: the public
zero-shot-rl code scores ``reach_top_right`` with the bottom-right target; here each task
uses its own.
"""

from __future__ import annotations

import numpy as np
from dm_control import composer
from dm_control.composer import initializers
from dm_control.composer.variation import distributions
from dm_control.manipulation.shared import arenas, constants, observations, robots, workspaces
from dm_control.utils import rewards

TARGET_RADIUS = 0.05  # hand-target distance within which reaching earns full reward
TIME_LIMIT = 10.0
TARGET_Z = 0.001  # the reference tasks' target height (their prop offset above the table)
TARGETS = {"reach_top_left": (-0.09, 0.09), "reach_top_right": (0.09, 0.09),
           "reach_bottom_left": (-0.09, -0.09), "reach_bottom_right": (0.09, -0.09)}
#: the site workspace's tool-centre-point box (dm_control's reach task with use_site=True)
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
        self.target_pos = (*target_xy, TARGET_Z)
        # a site in the world body: it has no joint and no geometry the hand can touch
        self._target = workspaces.add_target_site(body=self._arena.mjcf_model.worldbody, radius=TARGET_RADIUS,
                                                  visible=True, rgba=constants.RED, name="target_site")
        self._target.pos = self.target_pos
        self._task_observables = {}  # the target is not observed (see the module docstring)

    @property
    def root_entity(self):
        return self._arena

    @property
    def task_observables(self):
        return self._task_observables

    def get_reward(self, physics) -> float:
        hand = physics.bind(self._hand.tool_center_point).xpos
        target = physics.bind(self._target).xpos
        return float(rewards.tolerance(np.linalg.norm(hand - target), bounds=(0, TARGET_RADIUS),
                                       margin=TARGET_RADIUS))

    def initialize_episode(self, physics, random_state):
        self._hand.set_grasp(physics, close_factors=random_state.uniform())
        self._tcp_init(physics, random_state)
        physics.bind(self._target).pos = self.target_pos  # fixed: the reference draws it from a point box


def jaco(task: str, random=None, environment_kwargs=None) -> composer.Environment:
    return composer.Environment(JacoReach(TARGETS[task]), time_limit=TIME_LIMIT, random_state=random,
                                strip_singleton_obs_buffer_dim=True, **(environment_kwargs or {}))
