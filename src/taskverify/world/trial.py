"""Robot trials in the simulator: a scene, the arm holding the object at a demo-like start, and
the robot's miscalibrated belief of the goal.

:func:`setup_trial` is deterministic in its seed, so the closed loop and the open-loop
baseline of one trial see the same scene, start and calibration error:

* the scene: ``world.reset(instance, seed=seed, condition=condition)`` (table cloth, clutter,
  light, camera bump and the target's pose, as the recorder draws them);
* the start: drawn as the demonstrations' starts are (10-25 cm from the goal sideways, 8-20 cm
  above it, tilted and turned; :mod:`taskverify.world.episodes`), redrawn until the arm
  reaches it with every joint at least twice ``cfg.joint_margin_rad`` inside its limits (a
  safety layer with that margin must be able to move it), the object touches nothing, and
  both cameras see the target and at least half of the held object (:func:`in_view`: a
  robot starts where its cameras see what it holds, so that a trial the loop cannot start
  is the estimator's failure, not the set-up's);
* the belief: :func:`~taskverify.world.calibration.believed_goal`, the goal tool pose
  relative to a target pose off by the calibration error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from taskverify.config import GuideConfig
from taskverify.types import Pose3D
from taskverify.world.calibration import believed_goal
from taskverify.world.episodes import _start_pose
from taskverify.world.robot import IK_POSITION_TOL, pose_error


@dataclass(frozen=True)
class TrialScene:
    """One trial's set-up.

    Attributes
    ----------
    instance, condition : str
    seed : int
    start : Pose3D
        The tool (object part frame) pose the arm starts at.
    believed_goal : Pose3D
        The goal tool pose the robot believes in (calibration error included).
    goal : Pose3D
        The true goal tool pose (for reports only; a controller never sees it).
    """

    instance: str
    condition: str
    seed: int
    start: Pose3D
    believed_goal: Pose3D
    goal: Pose3D

    @property
    def calibration_error(self) -> tuple[float, float]:
        """Position (m) and angle (rad) between the believed and the true goal."""
        return pose_error(self.believed_goal, self.goal)


START_MIN_VISIBLE = 0.5  # share of the held object each camera must see at the start


def in_view(world) -> bool:
    """Every camera sees the target and at least ``START_MIN_VISIBLE`` of the held object
    (the gripper and the image border hide parts of it). Renders once; ground truth, for
    setting up the trial only."""
    views = world.observe().truth["views"]
    return all(
        v["target"]["visible"]
        and v["object"]["visible"]
        and v["object"]["visible_fraction"] >= START_MIN_VISIBLE
        for v in views.values()
    )


def setup_trial(
    world,
    instance: str,
    *,
    seed: int,
    condition: str = "same",
    cfg: GuideConfig | None = None,
    tries: int = 40,
) -> TrialScene:
    """Set up one robot trial in ``world`` (a :class:`~taskverify.world.sim.PyBulletWorld`
    with a robot); see the module docstring."""
    if world.robot is None:
        raise RuntimeError("robot trials need a world with a robot (PyBulletWorld(robot=True))")
    world.reset(instance, seed=seed, condition=condition)
    rng = np.random.default_rng([seed, 1])
    goal = world.goal_pose()
    axis = world.approach_axis()
    margin = 2.0 * (cfg or GuideConfig()).joint_margin_rad
    lo, hi = world.robot.joint_limits()
    start = None
    for _ in range(tries):
        pose = _start_pose(world, rng, goal, axis)
        if not world.robot.teleport(pose):
            continue
        got = world.robot.end_effector_pose()
        q = world.robot.joint_positions()
        inside = bool(np.all(q > lo + margin) and np.all(q < hi - margin))
        if inside and pose_error(got, pose)[0] < IK_POSITION_TOL and not world.in_contact():
            if not in_view(world):
                continue
            start = pose
            break
    if start is None:
        raise RuntimeError(f"no reachable start pose for {instance} (seed {seed})")
    belief = believed_goal(world, np.random.default_rng([seed, 2]), cfg)
    return TrialScene(instance, condition, int(seed), start, belief, goal)
