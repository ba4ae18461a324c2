"""Safety checks: every limit refuses what it should, the arm never moves on a refusal."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from taskverify.control.safety import SafeRobot, SafetyLimits, check_command
from taskverify.errors import InputError, SafetyError
from taskverify.types import Pose3D

from .fakes import DOWN, PointRobot

LIMITS = SafetyLimits((0.25, -0.45, 0.0), (0.95, 0.45, 0.40), 0.05, 0.3, 0.05)
HERE = Pose3D(np.array([0.6, 0.0, 0.2]), DOWN.as_quat())


def _at(dx=0.0, dy=0.0, dz=0.0, rot=DOWN) -> Pose3D:
    return Pose3D(HERE.position + np.array([dx, dy, dz]), rot.as_quat())


def test_a_small_step_inside_everything_passes():
    robot = PointRobot(HERE)
    cmd = _at(0.01, 0.02)
    v = check_command(HERE, cmd, LIMITS, robot.preview_ik(cmd), robot.joint_limits())
    assert v.ok, v


@pytest.mark.parametrize(
    ("command", "reason"),
    [
        (_at(dz=-0.21), "workspace"),  # below the table top
        (_at(dx=0.36), "workspace"),
        (_at(dx=0.03, dy=0.03, dz=0.03), "step"),  # 52 mm
        (_at(rot=Rotation.from_euler("z", 0.35) * DOWN), "rotation"),
    ],
)
def test_each_limit_refuses(command, reason):
    v = check_command(HERE, command, LIMITS, np.zeros(7), None)
    assert not v.ok and v.reason == reason, v


def test_non_finite_or_non_pose_commands_are_refused():
    bad = [
        SimpleNamespace(position=[np.nan, 0.0, 0.2], quaternion=[0, 0, 0, 1]),
        SimpleNamespace(position=[0.6, 0.0, 0.2], quaternion=[0, 0, 0, np.inf]),
        SimpleNamespace(position=[0.6, 0.0, 0.2], quaternion=[0, 0, 0, 2.0]),
        SimpleNamespace(position=[0.6, 0.0], quaternion=[0, 0, 0, 1]),
        "not a pose",
    ]
    for cmd in bad:
        v = check_command(HERE, cmd, LIMITS, np.zeros(7), None)
        assert not v.ok and v.reason == "finite", (cmd, v)


def test_joint_limits_with_margin_and_unreachable():
    lo, hi = -np.ones(7), np.ones(7)
    near = np.zeros(7)
    near[3] = 0.96  # within the 0.05 margin of the upper limit
    v = check_command(HERE, _at(0.01), LIMITS, near, (lo, hi))
    assert not v.ok and v.reason == "joint_limits" and "joint 3" in v.detail
    near[3] = 0.94
    assert check_command(HERE, _at(0.01), LIMITS, near, (lo, hi)).ok
    v = check_command(HERE, _at(0.01), LIMITS, None, (lo, hi))
    assert not v.ok and v.reason == "unreachable"


def test_safe_robot_counts_and_never_moves_on_refusal():
    robot = PointRobot(HERE)
    safe = SafeRobot(robot, LIMITS)
    safe.move_to(_at(0.01))
    with pytest.raises(SafetyError, match="step"):
        safe.move_to(_at(0.2))
    robot.lo[4] = -0.30  # a tight wrist joint: its margin ends at -0.25 rad
    with pytest.raises(SafetyError, match="joint_limits"):
        safe.move_to(Pose3D([0.61, 0.0, 0.2], (Rotation.from_euler("y", -0.28) * DOWN).as_quat()))
    assert len(robot.commands) == 1
    assert robot.pose == _at(0.01)
    assert safe.counts() == {
        "checked": 3,
        "refused": 2,
        "refused_by": {"step": 1, "joint_limits": 1},
    }


def test_a_robot_without_ik_preview_is_not_accepted():
    class Blind(PointRobot):  # every other method of the protocol
        preview_ik = None

    with pytest.raises(TypeError, match=r"Blind is not a .*Robot: it lacks preview_ik \("):
        SafeRobot(Blind(HERE))

    class Bare:
        def end_effector_pose(self):
            return HERE

    with pytest.raises(TypeError, match="lacks move_to, joint_positions, joint_limits, preview_ik"):
        SafeRobot(Bare())


def test_limits_are_validated():
    with pytest.raises(InputError):
        SafetyLimits((0.0, 0.0, 0.0), (1.0, -1.0, 1.0))
    with pytest.raises(InputError):
        SafetyLimits(max_step_m=float("nan"))
