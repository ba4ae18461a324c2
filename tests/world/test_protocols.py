"""The protocols, and the package import that does not need PyBullet."""

from __future__ import annotations

import subprocess
import sys

from taskverify.world import MoveResult, Robot, World
from taskverify.world.sim import PyBulletWorld

from .conftest import small_spec


def test_world_package_import_does_not_load_pybullet():
    code = (
        "import sys, taskverify.world, taskverify.world.protocols; "
        "assert 'pybullet' not in sys.modules, 'pybullet imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_simulated_world_and_robot_implement_the_protocols():
    with PyBulletWorld(small_spec("plier_strip"), robot=True, sensor_noise=False) as w:
        assert isinstance(w, World)
        w.reset(w.spec.instances[0].name, seed=0)
        assert isinstance(w.robot, Robot)
        res = w.robot.move_to(w.robot.end_effector_pose())
        assert isinstance(res, MoveResult) and res.reached
        frames = w.render()
        assert set(frames) == set(w.cameras)
        assert all(f.shape == (320, 400, 3) for f in frames.values())
        assert w.ground_truth()["success"] is False and w.is_success() is False
    assert w._closed
    with PyBulletWorld(small_spec("plier_strip"), robot=False) as w:
        assert w.robot is None
