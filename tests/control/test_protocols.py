"""The ``Robot`` and ``Estimator`` protocols: every implementation the loop is given has
every method, and an object that lacks one is refused with its name before any command."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from taskverify.control import GuidanceController, OracleEstimator, SafeRobot
from taskverify.status.estimator import TaskStatusEstimator
from taskverify.world.protocols import Estimator, Robot, World, missing_members
from taskverify.world.robot import KukaRobot

from .fakes import HoleRobot, PointRobot, ScriptedEstimator, fake_promp, goal_tool_pose


def test_the_estimators_satisfy_the_estimator_protocol():
    robot = PointRobot(goal_tool_pose())
    trained = TaskStatusEstimator(None, None, {}, {})  # the model's parts are not called
    for est in (trained, OracleEstimator(None), ScriptedEstimator(robot)):
        assert isinstance(est, Estimator), type(est).__name__
        assert missing_members(est, Estimator) == []
    # the annotation the controller's parameter has: a static checker reads it so
    as_protocol: Estimator = trained
    assert as_protocol is trained


def test_the_robots_satisfy_the_robot_protocol():
    assert missing_members(KukaRobot, Robot) == []  # the simulator's arm, without a world
    for robot in (PointRobot(goal_tool_pose()), HoleRobot(goal_tool_pose())):
        assert isinstance(robot, Robot)
        safe = SafeRobot(robot)
        assert isinstance(safe, Robot)  # the wrapper is a Robot too (preview_ik passes through)
        np.testing.assert_array_equal(
            safe.preview_ik(goal_tool_pose()), robot.preview_ik(goal_tool_pose())
        )


def test_missing_members_names_what_isinstance_misses():
    assert missing_members(object(), Estimator) == ["assess"]
    assert missing_members(SimpleNamespace(assess=None), Estimator) == ["assess"]
    assert missing_members(SimpleNamespace(assess=lambda frames, task=None: None), Estimator) == []
    # a property that may be None (a world without an arm) is present, not missing
    assert "robot" not in missing_members(SimpleNamespace(robot=None), World)


def test_an_object_without_assess_is_refused_as_the_estimator():
    robot = PointRobot(goal_tool_pose())
    with pytest.raises(TypeError, match="dict is not a .*Estimator: it lacks assess"):
        GuidanceController(robot, {}, fake_promp(), dict, "fake")
    # None: the open loop only, which looks at nothing
    blind = GuidanceController(robot, None, fake_promp(), dict, "fake", goal_prior=robot.pose)
    with pytest.raises(ValueError, match="needs an estimator"):
        blind.run()
    assert robot.commands == []
    assert blind.run_open_loop().records[0].status == "unknown"
