"""Success is true exactly when the task is geometrically done, for every built-in instance."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from taskverify.tasks import BUILTIN_TASKS, load_task
from taskverify.types import Pose3D
from taskverify.world.episodes import clearance_height
from taskverify.world.sim import PyBulletWorld


@pytest.mark.parametrize("task", BUILTIN_TASKS)
def test_goal_is_free_and_successful_and_near_misses_are_not(task):
    spec = load_task(task)
    tol = spec.success
    with PyBulletWorld(spec, sensor_noise=False) as w:
        for k, inst in enumerate(spec.instances):
            w.reset(inst.name, seed=k, hand=False)
            g = w.goal_pose()
            w.set_object_pose(g)
            assert w.is_success(), inst.name
            assert not w.in_contact(), f"{inst.name}: the goal interpenetrates the target"
            axis = w.approach_axis()
            ex = w.target_pose().matrix()[:3, 0]
            misses = {
                "above": Pose3D(g.position + axis * clearance_height(w), g.quaternion),
                "depth": Pose3D(g.position + axis * (tol.depth * 1.5), g.quaternion),
                "lateral": Pose3D(g.position + ex * (tol.position * 1.5), g.quaternion),
            }
            if inst.yaw_symmetry != 0:
                turn = Rotation.from_rotvec(axis * tol.angle * 1.5)
                misses["yaw"] = Pose3D(
                    g.position, (turn * Rotation.from_quat(g.quaternion)).as_quat()
                )
            for what, pose in misses.items():
                w.set_object_pose(pose)
                assert not w.is_success(), f"{inst.name}: {what}"
            # just inside the tolerance is still success
            w.set_object_pose(
                Pose3D(g.position + axis * tol.depth * 0.5 + ex * tol.position * 0.5, g.quaternion)
            )
            assert w.is_success(), inst.name


def test_world_success_is_the_task_predicate():
    from taskverify.tasks import is_success

    spec = load_task("toolbox")
    with PyBulletWorld(spec, sensor_noise=False) as w:
        w.reset("red_toolbox", seed=1)
        rng = np.random.default_rng(1)
        g = w.goal_pose()
        for _ in range(20):
            p = Pose3D(g.position + rng.normal(0, 0.006, 3), g.quaternion)
            w.set_object_pose(p)
            assert w.is_success() == is_success(spec, w.instance, p, w.target_pose())
