"""The geometric success predicate on the true relative pose (pure NumPy + SciPy).

The object's pose is expressed in the target's frame and compared with the goal pose of
the spec (``goal.offset``, ``goal.rpy``): lateral distance in the target's x-y plane, depth
distance along its z, and the rotation between them (tilt, plus yaw about the target's z
modulo the instance's yaw symmetry).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.geometry.angles import angular_distance
from taskverify.tasks.spec import Instance, TaskSpec
from taskverify.types import Pose3D


@dataclass(frozen=True)
class GoalError:
    """How far a relative pose is from the goal: metres and radians."""

    lateral: float
    depth: float
    yaw: float
    tilt: float

    def within(self, position: float, depth: float, angle: float) -> bool:
        return bool(
            self.lateral <= position
            and self.depth <= depth
            and self.yaw <= angle
            and self.tilt <= angle
        )


def relative_pose(object_pose: Pose3D, target_pose: Pose3D) -> tuple[np.ndarray, Rotation]:
    """Object pose in the target frame: position (3,) metres and rotation."""
    rt = Rotation.from_quat(target_pose.quaternion)
    ro = Rotation.from_quat(object_pose.quaternion)
    p = rt.inv().apply(object_pose.position - target_pose.position)
    return p, rt.inv() * ro


def goal_error(
    spec: TaskSpec, instance: Instance, object_pose: Pose3D, target_pose: Pose3D
) -> GoalError:
    """Distance of the object's true pose from its goal relative to the target."""
    p, r = relative_pose(object_pose, target_pose)
    d = p - np.asarray(spec.goal_offset)
    r_err = Rotation.from_euler("xyz", spec.goal_rpy).inv() * r
    z_axis = r_err.apply([0.0, 0.0, 1.0])
    tilt = float(np.arccos(np.clip(z_axis[2], -1.0, 1.0)))
    x_axis = r_err.apply([1.0, 0.0, 0.0])
    yaw = float(np.arctan2(x_axis[1], x_axis[0]))
    yaw_err = (
        0.0
        if instance.yaw_symmetry == 0
        else float(angular_distance(yaw, 0.0, instance.yaw_symmetry))
    )
    return GoalError(float(np.hypot(d[0], d[1])), float(abs(d[2])), yaw_err, tilt)


def is_success(
    spec: TaskSpec, instance: Instance, object_pose: Pose3D, target_pose: Pose3D
) -> bool:
    """True when the object is at its goal relative to the target within the tolerance."""
    tol = spec.success
    return goal_error(spec, instance, object_pose, target_pose).within(
        tol.position, tol.depth, tol.angle
    )
