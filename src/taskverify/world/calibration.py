"""Calibration error: the robot's belief of the target pose is off by a few mm and degrees.

A real set-up never knows exactly where the target is in the robot's frame (hand-eye
calibration, a bumped fixture, a worn gripper). :func:`believed_pose` draws such an error
for one trial: a translation of length between half and all of ``error_m`` (mostly
horizontal: the vertical component is scaled by ``vertical_fraction``), and a rotation of
between half and all of ``error_rad`` about the pose's own z axis plus a tilt of at most a
fifth of it. Executing a plan toward the believed pose open-loop therefore misses a task
whose tolerance is tighter than the error; visual feedback has to close the gap.

Defaults come from :class:`taskverify.config.GuideConfig` (``calibration_error_m``,
``calibration_error_rad``). Pure NumPy + SciPy.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.config import GuideConfig
from taskverify.types import Pose3D


def calibration_offset(
    rng: np.random.Generator,
    error_m: float | None = None,
    error_rad: float | None = None,
    vertical_fraction: float = 0.25,
) -> tuple[np.ndarray, Rotation]:
    """A random calibration error: translation (3,) metres and a rotation (pose frame).

    Parameters
    ----------
    rng : Generator
    error_m, error_rad : float, optional
        Size of the error (default ``GuideConfig()``'s): the translation's length is drawn
        in ``[error_m / 2, error_m]``, the yaw in ``+-[error_rad / 2, error_rad]``.
    vertical_fraction : float
        Scale of the vertical component of the translation direction.
    """
    g = GuideConfig()
    error_m = g.calibration_error_m if error_m is None else float(error_m)
    error_rad = g.calibration_error_rad if error_rad is None else float(error_rad)
    d = rng.normal(size=3)
    d[2] *= vertical_fraction
    d /= np.linalg.norm(d)
    shift = d * rng.uniform(0.5, 1.0) * error_m
    yaw = rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 1.0) * error_rad
    tilt_axis = np.array([*rng.normal(size=2), 0.0])
    tilt_axis /= np.linalg.norm(tilt_axis)
    tilt = rng.uniform(0.0, 0.2) * error_rad
    rot = Rotation.from_rotvec(tilt_axis * tilt) * Rotation.from_rotvec([0.0, 0.0, yaw])
    return shift, rot


def believed_pose(
    true_pose: Pose3D,
    rng: np.random.Generator,
    error_m: float | None = None,
    error_rad: float | None = None,
) -> Pose3D:
    """The pose the robot believes ``true_pose`` has, off by a random calibration error.

    The translation is applied in the world frame, the rotation in the pose's own frame
    (yaw about its z).
    """
    shift, rot = calibration_offset(rng, error_m, error_rad)
    q = (Rotation.from_quat(true_pose.quaternion) * rot).as_quat()
    return Pose3D(true_pose.position + shift, q)


def believed_goal(world, rng: np.random.Generator, cfg: GuideConfig | None = None) -> Pose3D:
    """The tool pose a robot with calibration error believes completes the task in
    ``world`` (a :class:`~taskverify.world.sim.PyBulletWorld`): the goal relative to a
    :func:`believed_pose` of the true target."""
    cfg = cfg or GuideConfig()
    target = believed_pose(
        world.target_pose(), rng, cfg.calibration_error_m, cfg.calibration_error_rad
    )
    return world.goal_pose(target)
