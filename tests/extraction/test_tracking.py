"""The particle filter through synthetic sequences with known motion."""

import math

import numpy as np

from taskverify.extraction import (
    PoseTracker,
    SearchParams,
    TrackParams,
    compute_features,
    learn_model,
)
from taskverify.geometry.angles import angular_distance

from .synthetic import ASYMMETRIC, background, draw_part, occlude, transform


def _sequence(T=24):
    return [
        (90 + 6 * t, 90 + 3 * t + 8 * math.sin(t / 4), 0.06 * t, 1.0 + 0.01 * t) for t in range(T)
    ]


def _setup(seed=5):
    rng = np.random.default_rng(seed)
    bg = background(rng)
    poses = _sequence()
    img0 = bg.copy()
    m0 = draw_part(img0, ASYMMETRIC, poses[0])
    model = learn_model(img0, m0, 1)
    rel = model.center - np.array(poses[0][:2])
    return bg, poses, model, rel


def test_tracks_through_motion_and_occlusion():
    bg, poses, model, rel = _setup()
    tracker = PoseTracker(model, SearchParams(), TrackParams(), np.random.default_rng(0))
    errors, angles = [], []
    for t, pose in enumerate(poses):
        img = bg.copy()
        draw_part(img, ASYMMETRIC, pose)
        if 8 <= t < 14:
            occlude(img, ASYMMETRIC, pose, 0.3)
        est = tracker.update(compute_features(img))
        assert not est.lost, t
        errors.append(np.hypot(*(est.pose[:2] - transform(rel[None], pose)[0])))
        angles.append(angular_distance(est.pose[2], pose[2]))
    assert np.median(errors) < 0.8 and max(errors) < 2.5
    assert np.median(angles) < 0.01 and max(angles) < 0.04


def test_flags_lost_while_out_of_view_and_recovers():
    bg, poses, model, rel = _setup(7)
    tracker = PoseTracker(model, SearchParams(), TrackParams(), np.random.default_rng(1))
    gone = range(8, 12)
    lost, after = [], []
    for t, pose in enumerate(poses[:18]):
        img = bg.copy()
        if t not in gone:
            draw_part(img, ASYMMETRIC, pose)
        est = tracker.update(compute_features(img))
        if t in gone:
            lost.append(est.lost)
        elif t >= 13:  # back in view: found again within a frame
            after.append(np.hypot(*(est.pose[:2] - transform(rel[None], pose)[0])))
            assert not est.lost
    assert all(lost)
    assert max(after) < 2.0
