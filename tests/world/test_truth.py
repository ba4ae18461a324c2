"""Recorded ground truth: image size, boxes that fit the masks, success boxes, phases."""

from __future__ import annotations

import numpy as np

from taskverify.dataset import Episode, Workspace, find_episodes
from taskverify.geometry import symmetry_period
from taskverify.tasks import is_success
from taskverify.types import Pose3D
from taskverify.world.truth import MASK_LABELS, mask_box


def _episodes(root, spec, kind):
    return find_episodes(Workspace(root).episodes_dir(spec.name, kind))


def test_every_kind_is_recorded_for_the_right_instances(tiny_recording):
    root, spec, summary = tiny_recording
    learned = {i.name for i in spec.instances_in("learned")}
    every = {i.name for i in spec.instances}
    assert {e.instance for e in _episodes(root, spec, "demo")} == learned
    assert {e.instance for e in _episodes(root, spec, "success")} == learned
    assert {e.instance for e in _episodes(root, spec, "eval")} == every
    assert summary.recorded == summary.episodes == 4


def test_frames_are_400x320_from_both_cameras_with_masks(tiny_recording):
    root, spec, _ = tiny_recording
    ep = _episodes(root, spec, "eval")[0]
    assert ep.cameras == ["base", "side"]
    assert ep.meta["mask_labels"]["object"] == MASK_LABELS["object"]
    for cam in ep.cameras:
        img = ep.image(0, cam)
        assert img.shape == (320, 400, 3) and img.dtype == np.uint8
        assert ep.mask(0, cam).shape == (320, 400)


def test_boxes_enclose_the_masks_tightly(tiny_recording):
    root, spec, _ = tiny_recording
    checked = 0
    for kind in ("demo", "success", "eval"):
        for ep in _episodes(root, spec, kind):
            for i, frame in enumerate(ep.frames):
                for cam in ep.cameras:
                    mask = ep.mask(i, cam)
                    view = frame["truth"]["views"][cam]
                    for role in ("object", "target"):
                        m = mask == MASK_LABELS[role]
                        box = view[role]["box"]
                        if not m.any():
                            assert box is None
                            continue
                        ys, xs = np.nonzero(m)
                        x0, y0, x1, y1 = box
                        assert x0 <= xs.min() - 0.5 + 1e-9 and xs.max() + 0.5 <= x1 + 1e-9
                        assert y0 <= ys.min() - 0.5 + 1e-9 and ys.max() + 0.5 <= y1 + 1e-9
                        assert box == mask_box(m)  # tight
                        checked += 1
                    s = view["success"]
                    if frame["truth"]["success"]:
                        union = (mask == 1) | (mask == 2)
                        assert s["box"] == mask_box(union)
                    else:
                        assert s["box"] is None and s["visible"] is False
    assert checked > 40


def test_truth_matches_the_poses_and_conventions(tiny_recording):
    root, spec, _ = tiny_recording
    half = symmetry_period(spec.symmetry_order) / 2
    n_success = 0
    for ep in _episodes(root, spec, "eval") + _episodes(root, spec, "success"):
        inst = spec.instance(ep.instance)
        for frame in ep.frames:
            t = frame["truth"]
            ok = is_success(
                spec, inst, Pose3D.from_dict(t["object_pose"]), Pose3D.from_dict(t["target_pose"])
            )
            assert ok == t["success"]
            n_success += ok
            for cam in ep.cameras:
                for role in ("object", "target"):
                    v = t["views"][cam][role]
                    assert -half <= v["theta"] < half
                    assert 0.0 <= v["visible_fraction"] <= 1.0
                    if v["visible"]:
                        x0, y0, x1, y1 = v["box"]
                        # the labelled centre lies in (or right next to) the visible box
                        assert x0 - 15 <= v["x"] <= x1 + 15 and y0 - 15 <= v["y"] <= y1 + 15
    assert n_success > 0


def test_demo_phase_is_normalised_time_and_ends_in_success(tiny_recording):
    root, spec, _ = tiny_recording
    for ep in _episodes(root, spec, "demo"):
        phases = [f["truth"]["phase"] for f in ep.frames]
        np.testing.assert_allclose(phases, np.linspace(0, 1, len(phases)))
        assert ep.frames[-1]["truth"]["success"]
        assert not ep.frames[0]["truth"]["success"]
        assert ep.meta["split"] == "learned" and ep.meta["kind"] == "demo"


def test_episode_manifests_validate(tiny_recording):
    root, spec, _ = tiny_recording
    for kind in ("demo", "success", "eval"):
        for ep in _episodes(root, spec, kind):
            again = Episode.load(ep.root)
            assert again.meta["config_hash"] == ep.meta["config_hash"]
