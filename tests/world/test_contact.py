"""Contact stops motion: a misaligned peg jams on the block, an aligned one goes in."""

from __future__ import annotations

import numpy as np
import pytest

from taskverify.types import Pose3D
from taskverify.world.contact import PENETRATION
from taskverify.world.protocols import Robot
from taskverify.world.robot import IK_POSITION_TOL, pose_error
from taskverify.world.sim import PyBulletWorld

from .conftest import small_spec

PEGS = ("red_square_peg", "blue_round_peg")


@pytest.fixture(scope="module")
def robot_world():
    w = PyBulletWorld(small_spec("insertion", PEGS), robot=True, sensor_noise=False)
    yield w
    w.close()


def _above(world, shift):
    g = world.goal_pose()
    t = world.target_pose().matrix()
    offset = t[:3, 0] * shift
    high = Pose3D(g.position + offset + [0.0, 0.0, 0.09], g.quaternion)
    low = Pose3D(g.position + offset, g.quaternion)
    return high, low


@pytest.mark.parametrize("instance", PEGS)
def test_aligned_peg_is_inserted_by_the_robot(robot_world, instance):
    w = robot_world
    w.reset(instance, seed=2)
    assert isinstance(w.robot, Robot)
    high, low = _above(w, 0.0)
    assert w.robot.move_to(high).reached
    assert not w.is_success()
    res = w.robot.move_to(low)
    assert res.reached and not res.stopped_by_contact
    assert pose_error(res.pose, low)[0] < IK_POSITION_TOL
    assert pose_error(w.robot.end_effector_pose(), low)[0] < IK_POSITION_TOL
    assert w.is_success()
    assert w.min_distance() >= PENETRATION


@pytest.mark.parametrize("instance", PEGS)
def test_peg_offset_by_twice_the_clearance_jams(robot_world, instance):
    w = robot_world
    w.reset(instance, seed=3)
    c = w.spec.parameters["clearance"]
    high, low = _above(w, 2 * c)
    assert w.robot.move_to(high).reached
    res = w.robot.move_to(low)
    assert res.stopped_by_contact and not res.reached and res.reason == "contact"
    assert not w.is_success()
    assert w.min_distance() >= PENETRATION  # stopped before interpenetrating
    # it rests on the block's top, not inside the hole
    depth = w.goal_error()[0]
    hole_depth = w.instance.target.params["hole_depth"]
    assert depth > hole_depth - 0.0015
    # pushing again does not get it in either
    again = w.robot.move_to(low)
    assert again.stopped_by_contact and not w.is_success()


def test_hand_motion_is_stopped_by_contact_too():
    with PyBulletWorld(small_spec("insertion", PEGS), sensor_noise=False) as w:
        w.reset("red_square_peg", seed=4)
        c = w.spec.parameters["clearance"]
        for shift, inserted in ((0.0, True), (2 * c, False)):
            high, low = _above(w, shift)
            w.set_object_pose(high)
            res = w.move_object(low)
            assert res.stopped_by_contact is (not inserted)
            assert w.is_success() is inserted
            assert w.min_distance() >= PENETRATION


def test_ik_reaches_tool_poses_within_half_a_millimetre(robot_world):
    w = robot_world
    w.reset("red_square_peg", seed=5)
    rng = np.random.default_rng(0)
    g = w.goal_pose()
    lo, hi = w.robot.joint_limits()
    assert lo.shape == hi.shape == (7,) and np.all(lo < hi)
    for _ in range(5):
        p = Pose3D(g.position + rng.uniform([-0.08, -0.08, 0.06], [0.08, 0.08, 0.2]), g.quaternion)
        res = w.robot.move_to(p)
        assert res.reached
        assert pose_error(w.robot.end_effector_pose(), p)[0] < IK_POSITION_TOL
        # the rendered object is where the robot says its tool is
        assert pose_error(w.object_pose(), p)[0] < IK_POSITION_TOL
        q = w.robot.joint_positions()
        assert np.all(q >= lo) and np.all(q <= hi)
