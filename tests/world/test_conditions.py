"""Conditions change the scene as documented; frames carry sensor noise."""

from __future__ import annotations

import numpy as np
import pytest

from taskverify.dataset import write_image
from taskverify.world.calibration import believed_goal, believed_pose
from taskverify.world.scene import sample_style
from taskverify.world.sim import PyBulletWorld
from taskverify.world.truth import MASK_LABELS

from .conftest import small_spec


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bg")
    write_image(folder / "blue.png", np.tile(np.array([20, 40, 230], np.uint8), (64, 64, 1)))
    w = PyBulletWorld(small_spec("insertion"), backgrounds=[str(folder / "blue.png")])
    yield w
    w.close()


def _table_colour(world):
    obs = world.observe()
    img, lab = obs.images["side"], obs.masks["side"]
    return img[lab == 0].reshape(-1, 3).mean(axis=0), obs


def test_training_scene_is_the_same_every_time(world):
    world.reset("red_square_peg", seed=1)
    a, _ = _table_colour(world)
    world.reset("red_square_peg", seed=2)
    b, _ = _table_colour(world)
    assert np.abs(a - b).max() < 12  # same cloth, light within a little


def test_background_condition_changes_cloth_adds_clutter_and_moves_light(world):
    world.reset("red_square_peg", seed=1)
    base, _ = _table_colour(world)
    lights, clutter, changed = set(), 0, 0
    for seed in range(4):
        world.reset("red_square_peg", seed=seed, condition="background")
        colour, obs = _table_colour(world)
        changed += np.abs(colour - base).max() > 15
        clutter += sum(int((m == MASK_LABELS["clutter"]).sum() > 50) for m in obs.masks.values())
        lights.add(tuple(np.round(world.style.light_direction, 2)))
    assert changed >= 3 and clutter >= 3 and len(lights) == 4


def test_background_images_become_table_cloths(world):
    seed = next(
        s
        for s in range(50)
        if sample_style("background", np.random.default_rng(s), world.backgrounds).cloth.startswith(
            "image:"
        )
    )
    world.reset("red_square_peg", seed=seed, condition="background")
    colour, _ = _table_colour(world)
    assert colour[2] > colour[0] + 40  # the blue image


def test_frames_have_sensor_noise_but_masks_do_not(world):
    world.reset("red_square_peg", seed=3)
    a, b = world.observe(), world.observe()
    diff = np.abs(a.images["base"].astype(int) - b.images["base"].astype(int))
    assert 0.5 < diff.mean() < 6.0
    np.testing.assert_array_equal(a.masks["base"], b.masks["base"])
    clean = PyBulletWorld(world.spec, sensor_noise=False)
    clean.reset("red_square_peg", seed=3)
    np.testing.assert_array_equal(clean.render()["base"], clean.render()["base"])
    clean.close()


def test_calibration_error_is_a_few_mm_and_degrees(world):
    world.reset("red_square_peg", seed=0)
    true = world.target_pose()
    rng = np.random.default_rng(0)
    for _ in range(50):
        b = believed_pose(true, rng, 0.008, 0.05)
        d = np.linalg.norm(b.position - true.position)
        assert 0.004 - 1e-9 <= d <= 0.008 + 1e-9
        dyaw = abs(np.angle(np.exp(1j * (b.yaw() - true.yaw()))))
        assert 0.02 <= dyaw <= 0.06
    goal = believed_goal(world, np.random.default_rng(1))
    world.set_object_pose(goal)
    assert not world.is_success()  # open loop with the believed pose misses
