"""The arm as the loop moves it: commands clipped to the safety limits, the held object's
centre from the tool pose."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from taskverify.control.guidance.state import TrialState
from taskverify.control.safety import SafeRobot
from taskverify.errors import SafetyError
from taskverify.types import Pose3D
from taskverify.world.protocols import MoveResult


def clip_step(current: Pose3D, target: Pose3D, max_m: float, max_rad: float) -> Pose3D:
    """``target``, or the pose that far along the way from ``current`` that neither the
    translation exceeds ``max_m`` (metres) nor the rotation ``max_rad`` (radians)."""
    d = target.position - current.position
    dist = float(np.linalg.norm(d))
    r0, r1 = Rotation.from_quat(current.quaternion), Rotation.from_quat(target.quaternion)
    turn = float((r0.inv() * r1).magnitude())
    s = 1.0
    if dist > max_m:
        s = min(s, max_m / dist)
    if turn > max_rad:
        s = min(s, max_rad / turn)
    if s >= 1.0:
        return target
    q = Slerp([0.0, 1.0], Rotation.from_quat(np.stack([current.quaternion, target.quaternion])))
    return Pose3D(current.position + s * d, q([s]).as_quat()[0])


class Arm:
    """A :class:`~taskverify.control.safety.SafeRobot` holding an object whose centre is
    known in the tool frame (the grasp is known to the robot).

    Parameters
    ----------
    robot : SafeRobot
    centre_in_tool : array (3,), metres
        The object's labelled centre in the tool frame.
    """

    def __init__(self, robot: SafeRobot, centre_in_tool=(0.0, 0.0, 0.0)):
        self.robot = robot
        self.centre_in_tool = np.asarray(centre_in_tool, float).reshape(3)

    def pose(self) -> Pose3D:
        """The tool pose now, from the arm's joints."""
        return self.robot.end_effector_pose()

    def centre(self, tool: Pose3D) -> np.ndarray:
        """The object's centre (3,) metres when the tool is at ``tool``."""
        return tool.position + Rotation.from_quat(tool.quaternion).apply(self.centre_in_tool)

    def tool_at(self, centre: np.ndarray, rot: Rotation) -> Pose3D:
        """The tool pose that puts the object's centre at ``centre`` with orientation ``rot``."""
        return Pose3D(centre - rot.apply(self.centre_in_tool), rot.as_quat())

    def command(self, state: TrialState, pose: Pose3D) -> MoveResult | None:
        """Send one command, clipped to 0.9 of the safety limits' step length and rotation
        (so that a clipped step is never refused for its length); None if the safety layer
        refused it. The clipped position is the step's ``state.last_command``."""
        lim = self.robot.limits
        now = self.robot.end_effector_pose()
        pose = clip_step(now, pose, 0.9 * lim.max_step_m, 0.9 * lim.max_rotation_rad)
        state.last_command = pose.position.tolist()
        try:
            return self.robot.move_to(pose)
        except SafetyError:
            return None
