"""The ExORL/URLB task definitions (thesis Appendix A, "ExORL"; facts in SPEC.md).

Each factory returns a dm_control ``control.Environment``; real ExORL datasets are
relabelled with these reward functions, so geometry, constants, initial-state
distributions and episode lengths follow the reference definitions. Every reward is a
product of ``dm_control.utils.rewards.tolerance`` terms in [0, 1].
"""

from __future__ import annotations

import collections
from pathlib import Path

import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.suite import base, common
from dm_control.suite import cheetah as dmc_cheetah
from dm_control.suite import quadruped as dmc_quadruped
from dm_control.suite import walker as dmc_walker
from dm_control.utils import rewards

# ------------------------------------------------------------------------------ walker
WALKER_STAND_HEIGHT = 1.2  # torso height above which standing earns full reward
WALKER_WALK_SPEED = 1.0
WALKER_RUN_SPEED = 8.0
WALKER_SPIN_SPEED = 5.0  # torso angular momentum (about y) above which flipping earns full reward


class WalkerFlip(dmc_walker.PlanarWalker):
    """Stand, then spin the torso: ``stand * (5 * spin + 1) / 6``."""

    def __init__(self, random=None):
        super().__init__(move_speed=0.0, random=random)

    def get_reward(self, physics):
        standing = rewards.tolerance(physics.torso_height(), bounds=(WALKER_STAND_HEIGHT, float("inf")),
                                     margin=WALKER_STAND_HEIGHT / 2)
        upright = (1 + physics.torso_upright()) / 2
        stand = (3 * standing + upright) / 4
        spin = rewards.tolerance(physics.named.data.subtree_angmom["torso"][1],
                                 bounds=(WALKER_SPIN_SPEED, float("inf")), margin=WALKER_SPIN_SPEED,
                                 value_at_margin=0, sigmoid="linear")
        return stand * (5 * spin + 1) / 6


def walker(task: str, random=None, environment_kwargs=None) -> control.Environment:
    physics = dmc_walker.Physics.from_xml_string(*dmc_walker.get_model_and_assets())
    if task == "flip":
        t = WalkerFlip(random=random)
    else:
        speed = {"stand": 0.0, "walk": WALKER_WALK_SPEED, "run": WALKER_RUN_SPEED}[task]
        t = dmc_walker.PlanarWalker(move_speed=speed, random=random)
    return control.Environment(physics, t, time_limit=dmc_walker._DEFAULT_TIME_LIMIT,
                               control_timestep=dmc_walker._CONTROL_TIMESTEP, **(environment_kwargs or {}))


# ----------------------------------------------------------------------------- cheetah
CHEETAH_SPEEDS = {"walk": 2.0, "run": 10.0, "walk_backward": -2.0, "run_backward": -10.0}


class CheetahMove(dmc_cheetah.Cheetah):
    """Move at (at least) a signed target speed; linear tolerance, margin = |speed|."""

    def __init__(self, speed: float, random=None):
        self._speed = speed
        super().__init__(random=random)

    def get_reward(self, physics):
        sign = np.sign(self._speed)
        target = abs(self._speed)
        return rewards.tolerance(sign * physics.speed(), bounds=(target, float("inf")), margin=target,
                                 value_at_margin=0, sigmoid="linear")


def cheetah(task: str, random=None, environment_kwargs=None) -> control.Environment:
    physics = dmc_cheetah.Physics.from_xml_string(*dmc_cheetah.get_model_and_assets())
    return control.Environment(physics, CheetahMove(CHEETAH_SPEEDS[task], random=random),
                               time_limit=dmc_cheetah._DEFAULT_TIME_LIMIT, **(environment_kwargs or {}))


# --------------------------------------------------------------------------- quadruped
QUADRUPED_WALK_SPEED = 0.5
QUADRUPED_RUN_SPEED = 5.0
QUADRUPED_JUMP_HEIGHT = 1.0  # centre-of-mass height above which jumping earns full reward
QUADRUPED_FLOOR = 10.0  # floor half-size: time limit x walk speed, as in URLB
QUADRUPED_ESCAPE_DISTANCE = 30.0  # the bowl's half-size in dm_control's escape


class QuadrupedTask(base.Task):
    """Quadruped tasks of URLB on a flat floor, random initial orientation; every reward
    is multiplied by the upright term."""

    def __init__(self, kind: str, random=None):
        self.kind = kind
        super().__init__(random=random)

    def initialize_episode(self, physics):
        orientation = self.random.randn(4)
        orientation /= np.linalg.norm(orientation)
        dmc_quadruped._find_non_contacting_height(physics, orientation)
        super().initialize_episode(physics)

    def get_observation(self, physics):
        return dmc_quadruped._common_observations(physics)

    def get_reward(self, physics) -> float:
        return float(self._reward(physics))

    def _reward(self, physics):
        if self.kind == "escape":
            far = rewards.tolerance(np.linalg.norm(physics.named.data.site_xpos["workspace"]),
                                    bounds=(QUADRUPED_ESCAPE_DISTANCE, float("inf")),
                                    margin=QUADRUPED_ESCAPE_DISTANCE, value_at_margin=0, sigmoid="linear")
            return dmc_quadruped._upright_reward(physics, deviation_angle=20) * far
        upright = dmc_quadruped._upright_reward(physics)
        if self.kind == "stand":
            return upright
        if self.kind in ("walk", "run"):
            speed = QUADRUPED_WALK_SPEED if self.kind == "walk" else QUADRUPED_RUN_SPEED
            value = physics.torso_velocity()[0]
        elif self.kind in ("roll", "roll_fast"):
            speed = QUADRUPED_WALK_SPEED if self.kind == "roll" else QUADRUPED_RUN_SPEED
            value = np.linalg.norm(physics.torso_velocity())
        elif self.kind == "jump":
            speed, value = QUADRUPED_JUMP_HEIGHT, physics.named.data.sensordata["center_of_mass"][2]
        else:
            raise ValueError(f"unknown quadruped task {self.kind!r}")
        return upright * rewards.tolerance(value, bounds=(speed, float("inf")), margin=speed,
                                           value_at_margin=0.5, sigmoid="linear")


def quadruped(task: str, random=None, environment_kwargs=None) -> control.Environment:
    xml = dmc_quadruped.make_model(floor_size=QUADRUPED_FLOOR)
    physics = dmc_quadruped.Physics.from_xml_string(xml, common.ASSETS)
    return control.Environment(physics, QuadrupedTask(task, random=random),
                               time_limit=dmc_quadruped._DEFAULT_TIME_LIMIT,
                               control_timestep=dmc_quadruped._CONTROL_TIMESTEP, **(environment_kwargs or {}))


# --------------------------------------------------------------------- point-mass maze
MAZE_XML = Path(__file__).with_name("point_mass_maze.xml")
MAZE_GOALS = {"reach_top_left": (-0.15, 0.15), "reach_top_right": (0.15, 0.15),
              "reach_bottom_left": (-0.15, -0.15), "reach_bottom_right": (0.15, -0.15)}
MAZE_TIME_LIMIT = 20.0
MAZE_START_X, MAZE_START_Y = (-0.29, -0.15), (0.15, 0.29)  # the top-left room


class MazePhysics(mujoco.Physics):
    def position(self) -> np.ndarray:
        return self.named.data.qpos[["root_x", "root_y"]].copy()

    def velocity(self) -> np.ndarray:
        return self.named.data.qvel[["root_x", "root_y"]].copy()

    def mass_to_target_dist(self) -> float:
        d = self.named.data.geom_xpos["target"] - self.named.data.geom_xpos["pointmass"]
        return float(np.linalg.norm(d[:2]))


class MazeReach(base.Task):
    """Reach a goal room's target; starts uniformly in the top-left room."""

    def __init__(self, goal: tuple[float, float], random=None):
        self.goal = np.asarray(goal, dtype=float)
        super().__init__(random=random)

    def initialize_episode(self, physics):
        physics.named.model.geom_pos["target"][:2] = self.goal
        physics.named.data.qpos["root_x"] = self.random.uniform(*MAZE_START_X)
        physics.named.data.qpos["root_y"] = self.random.uniform(*MAZE_START_Y)
        super().initialize_episode(physics)

    def get_observation(self, physics):
        return collections.OrderedDict(position=physics.position(), velocity=physics.velocity())

    def get_reward(self, physics):
        physics.named.model.geom_pos["target"][:2] = self.goal  # relabelling may reuse a physics
        size = physics.named.model.geom_size["target", 0]
        near = rewards.tolerance(physics.mass_to_target_dist(), bounds=(0, size), margin=size)
        small_control = rewards.tolerance(physics.control(), margin=1, value_at_margin=0,
                                          sigmoid="quadratic").mean()
        return near * (4 + small_control) / 5


def point_mass_maze(task: str, random=None, environment_kwargs=None) -> control.Environment:
    physics = MazePhysics.from_xml_string(MAZE_XML.read_text(), common.ASSETS)
    return control.Environment(physics, MazeReach(MAZE_GOALS[task], random=random),
                               time_limit=MAZE_TIME_LIMIT, **(environment_kwargs or {}))


def jaco(task: str, random=None, environment_kwargs=None):
    from .jaco import jaco as make_jaco  # composer-based; imported only when asked for

    return make_jaco(task, random=random, environment_kwargs=environment_kwargs)


JACO_TASKS = ("reach_top_left", "reach_top_right", "reach_bottom_left", "reach_bottom_right")

DOMAINS = {
    "walker": (walker, ("stand", "walk", "run", "flip")),
    "quadruped": (quadruped, ("stand", "walk", "run", "jump", "roll", "roll_fast", "escape")),
    "point_mass_maze": (point_mass_maze, tuple(MAZE_GOALS)),
    "cheetah": (cheetah, tuple(CHEETAH_SPEEDS)),
    "jaco": (jaco, JACO_TASKS),
}
