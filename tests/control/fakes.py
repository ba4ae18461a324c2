"""Small fakes for the guidance loop: a point robot, a scene, scripted estimators, a ProMP.

The scene: a target whose centre is at ``TARGET``; the task is done when the object's centre
(``CENTRE_IN_TOOL`` from the tool origin) is within 1.5 mm across and 3 mm in height of
``TARGET + GOAL_REL``. A floor (the "hole's bottom") stops the tool 2 mm below the goal.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.motion import ProMP
from taskverify.types import Pose3D, Status, TaskStatus
from taskverify.world.protocols import MoveResult

TARGET = np.array([0.6, 0.0, 0.02])
GOAL_REL = np.array([0.0, 0.0, 0.03])
CENTRE_IN_TOOL = np.array([0.0, 0.0, 0.05])
DOWN = Rotation.from_euler("x", np.pi)  # tool z pointing down, like a gripper
FLOOR_Z = (TARGET + GOAL_REL)[2] - 0.002  # the hole's bottom, for the object's centre


def centre_of(pose: Pose3D) -> np.ndarray:
    return pose.position + Rotation.from_quat(pose.quaternion).apply(CENTRE_IN_TOOL)


def goal_tool_pose(rot: Rotation = DOWN) -> Pose3D:
    return Pose3D(TARGET + GOAL_REL - rot.apply(CENTRE_IN_TOOL), rot.as_quat())


class PointRobot:
    """A tool that goes where it is told; joints are (x, y, z, rotation vector away from
    pointing down, 0).

    The y joint's limits (+-0.30 m) are tighter than the usual workspace box, so the joint
    check can refuse a command the box allows.
    """

    def __init__(self, start: Pose3D, floor_z: float | None = None):
        self.pose = start
        self.floor_z = floor_z
        self.commands: list[tuple[Pose3D, Pose3D]] = []  # (pose before, command)
        self.lo = np.array([0.0, -0.30, -1.0, -1.5, -1.5, -1.5, -1.0])
        self.hi = np.array([2.0, 0.30, 1.0, 1.5, 1.5, 1.5, 1.0])

    @staticmethod
    def joints_of(pose: Pose3D) -> np.ndarray:
        rv = (Rotation.from_quat(pose.quaternion) * DOWN.inv()).as_rotvec()
        return np.array([*pose.position, *rv, 0.0])

    def end_effector_pose(self) -> Pose3D:
        return self.pose

    def move_to(self, pose: Pose3D) -> MoveResult:
        self.commands.append((self.pose, pose))
        if self.floor_z is not None and centre_of(pose)[2] < self.floor_z:
            lifted = pose.position + np.array([0.0, 0.0, self.floor_z - centre_of(pose)[2]])
            self.pose = Pose3D(lifted, pose.quaternion)
            return MoveResult(False, True, self.pose, "contact", 1)
        self.pose = pose
        return MoveResult(True, False, pose, "reached", 1)

    def joint_positions(self) -> np.ndarray:
        return self.joints_of(self.pose)

    def joint_limits(self):
        return self.lo.copy(), self.hi.copy()

    def preview_ik(self, pose: Pose3D):
        q = self.joints_of(pose)
        return None if q[0] > 5.0 else q


class HoleRobot(PointRobot):
    """A point robot over a block with a hole: the object's centre stops 2 cm above the goal
    (the block's top) unless it is within ``clearance`` across of the hole's axis (the goal),
    where it goes down to the hole's bottom 2 mm below the goal. The block top reaches
    ``reach`` across from the hole; beyond it the object falls to the hole's bottom height
    too (the table)."""

    TOP = 0.02

    def __init__(self, start: Pose3D, clearance: float = 0.001, reach: float = 0.05):
        super().__init__(start, floor_z=FLOOR_Z)
        self.clearance, self.reach = clearance, reach

    def floor_at(self, centre: np.ndarray) -> float:
        d = float(np.hypot(*(centre[:2] - (TARGET + GOAL_REL)[:2])))
        return FLOOR_Z if (d <= self.clearance or d > self.reach) else FLOOR_Z + self.TOP

    def move_to(self, pose: Pose3D) -> MoveResult:
        self.floor_z = self.floor_at(centre_of(pose))
        # the block's side: an object below its top cannot move across into it
        if centre_of(self.pose)[2] < FLOOR_Z + self.TOP - 1e-9:
            if self.floor_at(centre_of(self.pose)) != self.floor_z:
                self.commands.append((self.pose, pose))
                return MoveResult(False, True, self.pose, "contact", 0)
        return super().move_to(pose)


def true_relative(robot: PointRobot, target=TARGET) -> np.ndarray:
    return centre_of(robot.end_effector_pose()) - target


def is_done(robot: PointRobot, target=TARGET) -> bool:
    d = true_relative(robot, target) - GOAL_REL
    return bool(np.hypot(d[0], d[1]) < 0.0015 and abs(d[2]) < 0.003)


class ScriptedEstimator:
    """Answers from the fake scene, each call of a kind taken from ``kinds`` (cycled):
    ``ok`` (the truth plus ``bias_m`` and ``noise_m``, and the target's position minus
    them; ``success`` when done), ``nan`` (in progress without a relative or target
    position: what a triangulation that failed leaves, since a ``TaskStatus`` cannot hold
    NaN), ``unknown``, ``jump`` (the truth plus up to +-0.5 m). Every answer is a real
    ``TaskStatus``."""

    def __init__(
        self,
        robot: PointRobot,
        kinds=("ok",),
        noise_m: float = 0.0,
        seed: int = 0,
        target=TARGET,
        bias_m=(0.0, 0.0, 0.0),
    ):
        self.robot = robot
        self.bias_m = np.asarray(bias_m, float)
        self.target = np.asarray(target, float)
        self.kinds = list(kinds)
        self.noise_m = noise_m
        self.rng = np.random.default_rng(seed)
        self.calls = 0
        self.given: list[str] = []

    def assess(self, frames, task=None):
        kind = self.kinds[self.calls % len(self.kinds)]
        self.calls += 1
        self.given.append(kind)
        task = task or "fake"
        if kind == "unknown":
            return TaskStatus(Status.UNKNOWN, 0.0, task)
        if kind == "nan":
            return TaskStatus(Status.IN_PROGRESS, 0.5, task)
        if is_done(self.robot, self.target) and kind == "ok":
            return TaskStatus(Status.SUCCESS, 0.95, task, phase=1.0)
        err = self.bias_m.copy()  # the relative position's error, the target's opposite
        if kind == "jump":
            err = err + self.rng.uniform(-0.5, 0.5, 3)
        elif self.noise_m:
            err = err + self.rng.normal(0.0, self.noise_m, 3)
        rel = true_relative(self.robot, self.target) + err
        return TaskStatus(
            Status.IN_PROGRESS, 0.8, task, relative_position=rel, target_position=self.target - err
        )


def fake_promp(n_demos: int = 8, seed: int = 0) -> ProMP:
    """Demonstrations in the fake scene: from 10-20 cm away and 8-14 cm up, over to 4 cm
    above the goal, then straight down."""
    rng = np.random.default_rng(seed)
    trajs = []
    pre = GOAL_REL + np.array([0.0, 0.0, 0.04])
    for _ in range(n_demos):
        a, r = rng.uniform(-np.pi, np.pi), rng.uniform(0.10, 0.20)
        start = np.array([r * np.cos(a), r * np.sin(a), rng.uniform(0.08, 0.14)])
        s = np.linspace(0.0, 1.0, 30)[:, None]
        approach = start + (pre - start) * s**0.8
        descent = pre + (GOAL_REL - pre) * np.linspace(0.0, 1.0, 12)[1:, None]
        trajs.append(np.concatenate([approach, descent, np.repeat(GOAL_REL[None], 4, 0)]))
    return ProMP(3, n_basis=12).fit(trajs)


def start_pose(rng: np.random.Generator) -> Pose3D:
    """A start like the demonstrations', tilted and turned a little."""
    a, r = rng.uniform(-np.pi, np.pi), rng.uniform(0.10, 0.20)
    centre = TARGET + np.array([r * np.cos(a), r * np.sin(a), rng.uniform(0.10, 0.16)])
    rot = Rotation.from_rotvec(rng.normal(0.0, 0.15, 3)) * DOWN
    return Pose3D(centre - rot.apply(CENTRE_IN_TOOL), rot.as_quat())
