"""The simulated KUKA iiwa: kinematic arm, precise IK, contact-stopped tool motion.

The arm is kinematic: joint angles are set from PyBullet's inverse kinematics (damped least
squares), refined iteratively from the current configuration until the *tool* pose error
is below :data:`IK_POSITION_TOL` (0.5 mm) and :data:`IK_ANGLE_TOL`. The tool frame is the
held object's part frame: the object (with a small two-finger gripper) is rigidly attached
to the flange, so ``end_effector_pose()`` is the object's true pose.

:meth:`KukaRobot.move_to` moves the tool along a straight line (and a slerp of its
orientation) in increments that move no point of the object by more than 1 mm; before each
increment is committed the world checks whether the object would interpenetrate the target
or the table (closest-point distance below -0.2 mm), and if so the motion stops at the last
free pose, as a jammed peg does.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from taskverify.types import Pose3D
from taskverify.world.protocols import MoveResult

if TYPE_CHECKING:
    from taskverify.world.sim import PyBulletWorld

KUKA_URDF = "kuka_iiwa/model.urdf"
EE_LINK = 6  # lbr_iiwa_link_7
FLANGE_OFFSET = 0.045  # flange face along link 7's z, metres
IK_POSITION_TOL = 5e-4  # metres, tool pose
IK_ANGLE_TOL = 2e-3  # radians, tool pose
MAX_STEP = 1e-3  # no point of the object moves more than this per increment, metres
REST_POSE = (0.0, 0.55, 0.0, -1.45, 0.0, 1.15, 0.0)  # elbow up, tool pointing down


def pose_to_matrix(pose: Pose3D) -> np.ndarray:
    """The (4, 4) homogeneous transform of ``pose``."""
    return pose.matrix()


def matrix_to_pose(m: np.ndarray) -> Pose3D:
    """The pose of a (4, 4) homogeneous transform."""
    q = Rotation.from_matrix(m[:3, :3]).as_quat()
    return Pose3D(m[:3, 3].copy(), q)


def pose_error(a: Pose3D, b: Pose3D) -> tuple[float, float]:
    """Position (metres) and rotation-angle (radians) difference of two poses."""
    dp = float(np.linalg.norm(a.position - b.position))
    dr = (Rotation.from_quat(a.quaternion).inv() * Rotation.from_quat(b.quaternion)).magnitude()
    return dp, float(dr)


def interpolate_poses(a: Pose3D, b: Pose3D, n: int) -> list[Pose3D]:
    """``n`` poses from just after ``a`` to ``b`` (inclusive): linear position, slerp."""
    if n < 1:
        return []
    rots = Rotation.from_quat(np.stack([a.quaternion, b.quaternion]))
    slerp = Slerp([0.0, 1.0], rots)
    s = np.arange(1, n + 1) / n
    qs = slerp(s).as_quat()
    return [
        Pose3D(a.position + (b.position - a.position) * si, qi)
        for si, qi in zip(s, qs, strict=True)
    ]


def n_increments(a: Pose3D, b: Pose3D, radius: float, max_step: float = MAX_STEP) -> int:
    """Increments needed so that no point within ``radius`` of the origin moves > max_step."""
    dp, dr = pose_error(a, b)
    return max(1, math.ceil((dp + dr * radius) / max_step))


class KukaRobot:
    """The iiwa of a :class:`~taskverify.world.sim.PyBulletWorld` (implements ``Robot``).

    Parameters
    ----------
    world : PyBulletWorld
        Owns the PyBullet client, the held object and the contact checks.
    base_position : (3,) metres
        Where the robot base stands (the world origin by default).
    """

    def __init__(self, world: PyBulletWorld, base_position=(0.0, 0.0, 0.0)):
        import pybullet_data

        self._world = world
        c = world.client
        c.setAdditionalSearchPath(pybullet_data.getDataPath())
        self.body = c.loadURDF(KUKA_URDF, list(base_position), useFixedBase=True)
        self.n_joints = c.getNumJoints(self.body)
        lo, hi = [], []
        for j in range(self.n_joints):
            info = c.getJointInfo(self.body, j)
            lo.append(info[8])
            hi.append(info[9])
        self._lo = np.array(lo)
        self._hi = np.array(hi)
        self._ranges = (self._hi - self._lo).tolist()
        self._t_l6_flange = np.eye(4)
        self._t_l6_flange[2, 3] = FLANGE_OFFSET
        self._t_flange_tool = np.eye(4)
        self.set_joints(np.array(REST_POSE))

    # ------------------------------------------------------------------ kinematics
    @property
    def client(self):
        return self._world.client

    def attach(self, t_flange_tool: np.ndarray) -> None:
        """Set the rigid transform from the flange to the tool (object part frame), (4, 4)."""
        self._t_flange_tool = np.asarray(t_flange_tool, float)

    def set_joints(self, q: np.ndarray) -> None:
        """Set the joint angles ``q`` (7,) radians directly (kinematic: no motion)."""
        for j in range(self.n_joints):
            self.client.resetJointState(self.body, j, float(q[j]))

    def joint_positions(self) -> np.ndarray:
        """Joint angles, radians, shape (7,)."""
        return np.array([self.client.getJointState(self.body, j)[0] for j in range(self.n_joints)])

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper joint limits, radians, each (7,)."""
        return self._lo.copy(), self._hi.copy()

    def _link_matrix(self) -> np.ndarray:
        st = self.client.getLinkState(self.body, EE_LINK, computeForwardKinematics=True)
        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(st[5]).as_matrix()
        m[:3, 3] = st[4]
        return m

    def flange_matrix(self) -> np.ndarray:
        """Flange pose in the world, (4, 4)."""
        return self._link_matrix() @ self._t_l6_flange

    def end_effector_pose(self) -> Pose3D:
        """The tool pose = the held object's part frame in the world."""
        return matrix_to_pose(self.flange_matrix() @ self._t_flange_tool)

    def _link_target(self, tool: Pose3D) -> np.ndarray:
        return tool.matrix() @ np.linalg.inv(self._t_flange_tool) @ np.linalg.inv(self._t_l6_flange)

    def solve_ik(
        self, tool: Pose3D, from_rest: bool = False, max_rounds: int = 40
    ) -> np.ndarray | None:
        """Joint angles (7,) that put the tool at ``tool`` within the IK tolerances, or None.

        Starts from the current joints (or, with ``from_rest``, from the elbow-up rest
        configuration) and repeats damped-least-squares IK from each result. The joints are
        left at the solution on success and restored on failure.
        """
        c = self.client
        q0 = self.joint_positions()
        target = self._link_target(tool)
        pos = target[:3, 3].tolist()
        orn = Rotation.from_matrix(target[:3, :3]).as_quat().tolist()
        if from_rest:
            self.set_joints(np.array(REST_POSE))
            q = c.calculateInverseKinematics(
                self.body,
                EE_LINK,
                pos,
                orn,
                lowerLimits=self._lo.tolist(),
                upperLimits=self._hi.tolist(),
                jointRanges=self._ranges,
                restPoses=list(REST_POSE),
                maxNumIterations=100,
            )
            self.set_joints(np.array(q[: self.n_joints]))
        for _ in range(max_rounds):
            got = self.end_effector_pose()
            dp, dr = pose_error(got, tool)
            q = self.joint_positions()
            if dp < IK_POSITION_TOL and dr < IK_ANGLE_TOL:
                if np.all(q >= self._lo - 1e-9) and np.all(q <= self._hi + 1e-9):
                    return q
                break
            q = c.calculateInverseKinematics(
                self.body, EE_LINK, pos, orn, maxNumIterations=50, residualThreshold=1e-7
            )
            self.set_joints(np.clip(np.array(q[: self.n_joints]), self._lo, self._hi))
        self.set_joints(q0)
        return None

    def preview_ik(self, tool: Pose3D) -> np.ndarray | None:
        """Joint angles (7,) radians that would put the tool at ``tool``, solved from the
        current configuration as :meth:`move_to` does, or None; the arm does not move.

        What a safety layer checks against the joint limits before it lets a command run.
        """
        q0 = self.joint_positions()
        try:
            q = self.solve_ik(tool)
        finally:
            self.set_joints(q0)
        return None if q is None else np.asarray(q, float)

    # ------------------------------------------------------------------ motion
    def teleport(self, tool: Pose3D) -> bool:
        """Put the tool at ``tool`` without a path or contact checks (scene set-up)."""
        q = self.solve_ik(tool, from_rest=True)
        if q is None:
            q = self.solve_ik(tool, from_rest=False)
        self._world.sync_attached()
        return q is not None

    def move_to(self, pose: Pose3D) -> MoveResult:
        """Move the tool to ``pose`` in <= 1 mm increments; stop before interpenetration."""
        start = self.end_effector_pose()
        n = n_increments(start, pose, self._world.object_radius)
        current = start
        for i, step in enumerate(interpolate_poses(start, pose, n)):
            q_prev = self.joint_positions()
            if self.solve_ik(step) is None:
                self.set_joints(q_prev)
                self._world.sync_attached()
                return MoveResult(False, False, self.end_effector_pose(), "unreachable", i)
            self._world.sync_attached()
            if self._world.in_contact():
                self.set_joints(q_prev)
                self._world.sync_attached()
                return MoveResult(False, True, self.end_effector_pose(), "contact", i)
            current = self.end_effector_pose()
        dp, dr = pose_error(current, pose)
        ok = dp < IK_POSITION_TOL and dr < IK_ANGLE_TOL
        return MoveResult(ok, False, current, "reached" if ok else "unreachable", n)
