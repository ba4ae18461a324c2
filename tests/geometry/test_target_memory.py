"""The memory of a resting target's image position: per camera, the median of its sightings,
the last angle, forgotten on reset."""

from __future__ import annotations

import numpy as np
import pytest

from taskverify.geometry.target_memory import TargetMemory
from taskverify.types import Pose2D


def test_the_median_per_camera_ignores_a_false_sighting():
    memory = TargetMemory()
    for xy in ([10.0, 20.0], [11.0, 21.0], [400.0, -50.0], [12.0, 19.0]):
        memory.add("base", xy, theta=0.1)
    memory.add("side", np.array([5.0, 6.0]), theta=-0.3)
    assert memory.cameras == ["base", "side"] and "base" in memory and "top" not in memory
    np.testing.assert_allclose(memory.position("base"), [11.5, 19.5])
    assert memory.poses() == {"base": Pose2D(11.5, 19.5, 0.1), "side": Pose2D(5.0, 6.0, -0.3)}
    with pytest.raises(KeyError):
        memory.position("top")


def test_a_sighting_is_copied_and_the_last_angle_kept():
    memory = TargetMemory()
    xy = np.array([1.0, 2.0])
    memory.add("base", xy, 0.5)
    xy[0] = 99.0  # the caller's array changes after: the memory does not
    memory.add("base", [3.0, 4.0], 0.7)
    np.testing.assert_allclose(memory.position("base"), [2.0, 3.0])
    assert memory.poses()["base"].theta == 0.7
    memory.reset()
    assert memory.cameras == [] and memory.poses() == {}
