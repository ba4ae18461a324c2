"""Safety limits in front of the robot: every command is checked before it moves the arm.

A :class:`SafeRobot` wraps any :class:`~taskverify.world.protocols.Robot` and checks each
``move_to`` command, in this order:

1. **finite**: the pose's numbers are finite (a NaN never reaches the arm);
2. **workspace**: the tool position lies in an axis-aligned box around the table workspace
   (world frame, metres); the box is convex, so the straight path from a pose inside it
   stays inside;
3. **step length**: the command is at most ``max_step_m`` from the current tool position and
   turns the tool by at most ``max_rotation_rad``;
4. **joint limits**: an inverse-kinematics *preview* (``robot.preview_ik(pose)``, part of
   the ``Robot`` protocol: it solves without moving) has a solution, and every joint of it
   is at least ``joint_margin_rad`` inside the robot's limits.

A refused command raises :class:`~taskverify.errors.SafetyError` and the arm does not move;
the guidance loop then holds and observes again. The wrapper counts the commands it checked
and refused (by reason), so a trial can report them. Pure NumPy + SciPy; nothing here knows
the simulator.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.config import GuideConfig
from taskverify.errors import InputError, SafetyError
from taskverify.types import Pose3D
from taskverify.world.protocols import MoveResult, Robot, missing_members

REASONS = ("finite", "workspace", "step", "rotation", "unreachable", "joint_limits")


@dataclass(frozen=True)
class SafetyLimits:
    """What a command must satisfy before the arm moves.

    Attributes
    ----------
    workspace_min, workspace_max : tuple of 3 floats, metres
        Corners of the box (world frame) the tool position must stay in.
    max_step_m : float, metres
        Largest distance of a command from the current tool position.
    max_rotation_rad : float, radians
        Largest rotation of a command relative to the current tool orientation.
    joint_margin_rad : float, radians
        Every joint of the previewed solution keeps at least this distance to its limits.
    """

    workspace_min: tuple[float, float, float] = (0.25, -0.45, 0.0)
    workspace_max: tuple[float, float, float] = (0.95, 0.45, 0.40)
    max_step_m: float = 0.05
    max_rotation_rad: float = 0.3
    joint_margin_rad: float = 0.05

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.workspace_min, float), np.asarray(self.workspace_max, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite([*lo, *hi])):
            raise InputError(None, f"workspace corners must be 3 finite numbers, got {lo}, {hi}")
        if np.any(lo >= hi):
            raise InputError(
                None, f"workspace_min {lo.tolist()} must be below workspace_max {hi.tolist()}"
            )
        for name in ("max_step_m", "max_rotation_rad", "joint_margin_rad"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InputError(None, f"must be a finite number >= 0, got {v!r}", name)

    @classmethod
    def from_config(cls, cfg: GuideConfig) -> SafetyLimits:
        """The limits of a :class:`~taskverify.config.GuideConfig`."""
        return cls(
            tuple(cfg.workspace_min),
            tuple(cfg.workspace_max),
            cfg.max_step_m,
            cfg.max_rotation_rad,
            cfg.joint_margin_rad,
        )


@dataclass(frozen=True)
class Verdict:
    """Result of checking one command: ``ok``, or the first failed check and why."""

    ok: bool
    reason: str = ""
    detail: str = ""


def check_command(
    current: Pose3D,
    command,
    limits: SafetyLimits,
    joints: np.ndarray | None = None,
    joint_limits: tuple[np.ndarray, np.ndarray] | None = None,
    *,
    preview_done: bool = True,
) -> Verdict:
    """Check a command against the limits (a pure function; see the module docstring).

    Parameters
    ----------
    current : Pose3D
        The tool pose now.
    command : Pose3D or any object with ``position`` (3,) m and ``quaternion`` (4,) xyzw
        The commanded tool pose (validated here: it may hold NaN).
    limits : SafetyLimits
    joints : array, shape (n_joints,), radians, optional
        The previewed joint solution of ``command``; None when the preview found none.
    joint_limits : (lower, upper), each shape (n_joints,), radians, optional
        The robot's joint limits.
    preview_done : bool
        False skips the joint check (only for callers that checked the pose first and will
        preview afterwards, as :class:`SafeRobot` does to spare the IK of a doomed command).
    """
    try:
        pos = np.asarray(command.position, dtype=float).reshape(-1)
        quat = np.asarray(command.quaternion, dtype=float).reshape(-1)
    except (AttributeError, TypeError, ValueError):
        return Verdict(False, "finite", f"not a pose: {command!r}")
    if pos.shape != (3,) or quat.shape != (4,) or not np.all(np.isfinite([*pos, *quat])):
        return Verdict(False, "finite", f"position {pos.tolist()}, quaternion {quat.tolist()}")
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > 1e-3:
        return Verdict(False, "finite", f"quaternion norm {norm:.4g} is not 1")
    lo, hi = np.asarray(limits.workspace_min), np.asarray(limits.workspace_max)
    if np.any(pos < lo) or np.any(pos > hi):
        return Verdict(
            False, "workspace", f"position {np.round(pos, 4).tolist()} outside [{lo}, {hi}]"
        )
    step = float(np.linalg.norm(pos - current.position))
    if step > limits.max_step_m:
        return Verdict(False, "step", f"step {step * 1000:.1f} mm > {limits.max_step_m * 1000} mm")
    turn = (
        Rotation.from_quat(current.quaternion).inv() * Rotation.from_quat(quat / norm)
    ).magnitude()
    if turn > limits.max_rotation_rad:
        return Verdict(
            False, "rotation", f"rotation {turn:.3f} rad > {limits.max_rotation_rad} rad"
        )
    if not preview_done:
        return Verdict(True)
    if joints is None:
        return Verdict(False, "unreachable", "no inverse-kinematics solution")
    q = np.asarray(joints, float)
    if joint_limits is not None:
        jlo, jhi = (np.asarray(a, float) for a in joint_limits)
        m = limits.joint_margin_rad
        bad = np.flatnonzero((q < jlo + m) | (q > jhi - m) | ~np.isfinite(q))
        if bad.size:
            j = int(bad[0])
            return Verdict(
                False,
                "joint_limits",
                f"joint {j} at {q[j]:.3f} rad, limits [{jlo[j]:.3f}, {jhi[j]:.3f}] - {m} margin",
            )
    return Verdict(True)


class SafeRobot:
    """A :class:`~taskverify.world.protocols.Robot` whose commands pass the safety checks.

    Parameters
    ----------
    robot : Robot
        The arm: every method of the :class:`~taskverify.world.protocols.Robot` protocol,
        ``preview_ik`` included (without it the joint-limit check could not run before a
        move).
    limits : SafetyLimits, optional
        Default: ``SafetyLimits()``.

    Raises
    ------
    TypeError
        ``robot`` lacks a method of the protocol (named in the message): refused here,
        before any command, rather than at the first move.

    Attributes
    ----------
    checked : int
        Commands checked.
    refused : collections.Counter
        Refused commands by reason (:data:`REASONS`).
    """

    def __init__(self, robot: Robot, limits: SafetyLimits | None = None):
        if not isinstance(robot, Robot):
            missing = missing_members(robot, Robot)
            why = (
                " (preview_ik(pose) -> joints or None: what the joint-limit check runs "
                "before every move)"
                if "preview_ik" in missing
                else ""
            )
            raise TypeError(
                f"{type(robot).__name__} is not a taskverify.world.protocols.Robot: it lacks "
                f"{', '.join(missing)}{why}"
            )
        self.robot = robot
        self.limits = limits or SafetyLimits()
        self.checked = 0
        self.refused: Counter[str] = Counter()

    @property
    def n_refused(self) -> int:
        return int(sum(self.refused.values()))

    def counts(self) -> dict[str, object]:
        """``{"checked": n, "refused": n, "refused_by": {reason: n}}`` for a trial record."""
        return {
            "checked": self.checked,
            "refused": self.n_refused,
            "refused_by": dict(self.refused),
        }

    def check(self, pose) -> Verdict:
        """Check ``pose`` against every limit (counts it) without moving."""
        self.checked += 1
        current = self.robot.end_effector_pose()
        v = check_command(current, pose, self.limits, preview_done=False)
        if v.ok:
            joints = self.robot.preview_ik(pose)
            v = check_command(current, pose, self.limits, joints, self.robot.joint_limits())
        if not v.ok:
            self.refused[v.reason] += 1
        return v

    def move_to(self, pose: Pose3D) -> MoveResult:
        """Check ``pose``; move there if it passes, else raise SafetyError (the arm stays)."""
        v = self.check(pose)
        if not v.ok:
            raise SafetyError(f"command refused ({v.reason}): {v.detail}")
        return self.robot.move_to(pose)

    # the rest of the Robot protocol passes through
    def end_effector_pose(self) -> Pose3D:
        return self.robot.end_effector_pose()

    def joint_positions(self) -> np.ndarray:
        return self.robot.joint_positions()

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        return self.robot.joint_limits()

    def preview_ik(self, pose: Pose3D) -> np.ndarray | None:
        """The wrapped arm's preview (no check: nothing moves)."""
        return self.robot.preview_ik(pose)
