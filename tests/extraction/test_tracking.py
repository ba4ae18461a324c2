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


SLAB_X = 230  # a known part (a block) covers the image right of this column


def _slide_behind(T=28, seed=3):
    """A part sliding right behind a fixed slab, then resting with 7 % of it in view
    (a peg in its hole)."""
    rng = np.random.default_rng(seed)
    bg = background(rng)
    poses = [
        (min(150 + 5.5 * t, 264), 160 + 0.5 * min(t, 20), 0.01 * min(t, 20), 1.0) for t in range(T)
    ]
    img0 = bg.copy()
    m0 = draw_part(img0, ASYMMETRIC, poses[0])
    model = learn_model(img0, m0, 1)
    rel = model.center - np.array(poses[0][:2])
    occluder = np.zeros(bg.shape[:2], bool)
    occluder[:, SLAB_X:] = True

    def frame(t, part=True):
        img = bg.copy()
        if part:
            draw_part(img, ASYMMETRIC, poses[t])
        img[:, SLAB_X:] = (90, 90, 95)
        return img

    return poses, model, rel, occluder, frame


def test_a_part_sinking_behind_a_known_one_stays_tracked_by_what_is_in_view():
    poses, model, rel, occluder, frame = _slide_behind()
    runs = {}
    for name, occ in (("plain", None), ("occluder", occluder)):
        tracker = PoseTracker(model, SearchParams(), TrackParams(), np.random.default_rng(0))
        lost, errors = [], []
        for t in range(len(poses)):
            est = tracker.update(compute_features(frame(t)), occ)
            lost.append(est.lost)
            if not est.lost:
                errors.append(np.hypot(*(est.pose[:2] - transform(rel[None], poses[t])[0])))
        runs[name] = (lost, errors)
    plain_lost, _ = runs["plain"]
    occ_lost, occ_errors = runs["occluder"]
    assert sum(plain_lost) >= 5  # by its whole-model score it is lost once it rests
    assert sum(occ_lost) == 0
    assert max(occ_errors) < 5.0


def test_a_part_gone_from_beside_a_known_one_is_still_lost():
    _, model, _, occluder, frame = _slide_behind()
    tracker = PoseTracker(model, SearchParams(), TrackParams(), np.random.default_rng(0))
    for t in range(6):
        assert not tracker.update(compute_features(frame(t)), occluder).lost
    # the part is taken away (not hidden): the slab beside it must not keep it alive
    for t in range(6, 10):
        assert tracker.update(compute_features(frame(t, part=False)), occluder).lost, t


def test_a_scale_from_elsewhere_keeps_a_half_hidden_growing_part_in_place():
    # a featureless bar grows (comes nearer) while ever more of one end is hidden: on its
    # own the filter fits a smaller bar to what is in view, which slides down the bar's
    # length; told the scale (as the other cameras' triangulation tells it), it does not
    from .synthetic import RECTANGLE

    rng = np.random.default_rng(0)
    bg = background(rng)
    poses = [(120 + 4 * t, 150 + t, 0.02 * t, 1.0 + 0.015 * t) for t in range(24)]
    img0 = bg.copy()
    model = learn_model(img0, draw_part(img0, RECTANGLE, poses[0]), 2)
    rel = model.center - np.array(poses[0][:2])
    result = {}
    for told in (False, True):
        tracker = PoseTracker(model, SearchParams(), TrackParams(), np.random.default_rng(0))
        errors, scales = [], []
        for t, pose in enumerate(poses):
            img = bg.copy()
            draw_part(img, RECTANGLE, pose)
            if t > 0:
                occlude(img, RECTANGLE, pose, min(0.45, 0.05 * t))
            est = tracker.update(compute_features(img), scale=pose[3] if told and t else None)
            assert not est.lost, (told, t)
            errors.append(np.hypot(*(est.pose[:2] - transform(rel[None], pose)[0])))
            scales.append(abs(est.pose[3] / pose[3] - 1.0))
        result[told] = (np.median(errors[12:]), np.median(scales[12:]))
    (err_own, scale_own), (err_told, scale_told) = result[False], result[True]
    assert err_told < 1.0 and scale_told < 0.02
    assert err_own > 2 * err_told and scale_own > 2 * scale_told
