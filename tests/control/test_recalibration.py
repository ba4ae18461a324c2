"""The camera check: a bumped camera's turn recovered from the held object's pixels, outliers
dropped, small turns (the estimator's own bias) left alone, the target re-triangulated."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from taskverify.config import GuideConfig
from taskverify.control import GuidanceController
from taskverify.control.recalibration import (
    CameraCheck,
    ViewFeatures,
    image_shift,
    rotated,
    rotation_offset,
    view_turn,
)
from taskverify.geometry import PinholeCamera, triangulate
from taskverify.types import Pose2D, Status, TaskStatus

from .fakes import (
    CENTRE_IN_TOOL,
    HoleRobot,
    centre_of,
    fake_promp,
    goal_tool_pose,
    is_done,
    start_pose,
)
from .fakes import TARGET as FAKE_TARGET

CAMS = {
    "base": PinholeCamera.look_at("base", [0.10, -0.35, 0.50], [0.6, 0, 0.05], fov_y_deg=34),
    "side": PinholeCamera.look_at("side", [0.75, 0.55, 0.40], [0.6, 0, 0.05], fov_y_deg=34),
}
TARGET = np.array([0.6, 0.02, 0.025])


def _approach(rng, n=12) -> np.ndarray:
    """Object centres along an approach: from 15 cm off and 12 cm up to just above the target."""
    a = rng.uniform(-np.pi, np.pi)
    start = TARGET + np.array([0.15 * np.cos(a), 0.15 * np.sin(a), 0.12])
    s = np.linspace(0.0, 1.0, n)[:, None]
    return start + s * (TARGET + np.array([0, 0, 0.05]) - start) + rng.normal(0, 0.003, (n, 3))


def _bump(cam, deg, rng) -> tuple[PinholeCamera, Rotation]:
    axis = rng.normal(size=3)
    rot = Rotation.from_rotvec(math.radians(deg) * axis / np.linalg.norm(axis))
    return rotated(cam, rot), rot


@pytest.mark.parametrize("seed", range(5))
def test_the_turn_of_a_bumped_camera_is_recovered_despite_outliers(seed):
    rng = np.random.default_rng(seed)
    cam = CAMS["base"]
    true_cam, rot = _bump(cam, rng.uniform(2.0, 4.0), rng)
    pts = _approach(rng, 15)
    px = true_cam.project(pts) + rng.normal(0, 1.0, (15, 2))
    px[3] += [40.0, -25.0]  # false detections
    px[9] += [-120.0, 60.0]
    px[11] += [15.0, 12.0]
    est, kept = rotation_offset(cam, pts, px)
    # the turn about the optical axis is the least constrained by rays in a narrow cone;
    # what matters is where the corrected camera sees the target
    assert math.degrees((est * rot.inv()).magnitude()) < 1.0
    err = rotated(cam, est).project(TARGET) - true_cam.project(TARGET)
    assert np.linalg.norm(err) < 1.0
    assert not kept[[3, 9, 11]].any() and kept.sum() >= 11
    np.testing.assert_allclose(
        rotated(cam, est).project(pts[:2]), true_cam.project(pts[:2]), atol=1.5
    )


def test_the_check_corrects_bumped_cameras_and_places_the_target():
    rng = np.random.default_rng(7)
    truth = {n: _bump(c, 3.0, rng)[0] for n, c in CAMS.items()}
    check = CameraCheck(CAMS)
    for p in _approach(rng, 10):
        poses = {
            n: SimpleNamespace(x=u, y=v)
            for n, (u, v) in ((n, c.project(p)) for n, c in truth.items())
        }
        check.add(p, poses)
    assert sorted(check.corrected) == ["base", "side"]
    assert all(abs(math.degrees(t) - 3.0) < 0.1 for t in check.turns.values())
    assert all(v > 15.0 for v in check.shifts.values())
    seen = {
        n: SimpleNamespace(x=u, y=v)
        for n, (u, v) in ((n, c.project(TARGET)) for n, c in truth.items())
    }
    np.testing.assert_allclose(check.target_position(seen), TARGET, atol=5e-4)
    # with the calibration as it was, the same pixels put the target centimetres off
    naive = triangulate(
        list(CAMS.values()), np.stack([[c.project(TARGET)] for c in truth.values()])
    )[0]
    assert np.linalg.norm(naive - TARGET) > 0.01


def test_a_small_turn_or_a_biased_estimate_is_left_alone():
    """A bias of 6 px on the held object (the estimator's, not the camera's) turns the fit by
    about 0.7 degrees, 6 px: under the 15 px gate nothing is corrected, and the target comes
    from the estimator."""
    rng = np.random.default_rng(3)
    check = CameraCheck(CAMS)
    for p in _approach(rng, 12):
        check.add(
            p,
            {
                n: SimpleNamespace(x=c.project(p)[0] - 6.0, y=c.project(p)[1])
                for n, c in CAMS.items()
            },
        )
    assert set(check.turns) == {"base", "side"} and check.corrected == {}
    assert all(4.0 < v < 8.0 for v in check.shifts.values()), check.shifts
    seen = {
        n: SimpleNamespace(x=u, y=v)
        for n, (u, v) in ((n, c.project(TARGET)) for n, c in CAMS.items())
    }
    assert check.target_position(seen) is None


def test_rays_that_do_not_determine_a_turn_give_none():
    cam = CAMS["base"]
    p = np.repeat((TARGET + np.array([0, 0, 0.1]))[None], 4, axis=0)  # one ray, four times
    rot, kept = rotation_offset(cam, p, cam.project(p) + 20.0)
    assert rot is None and not kept.any()


def test_too_few_or_clustered_pairs_are_not_judged_and_junk_is_skipped():
    check = CameraCheck(CAMS)
    p = TARGET + np.array([0, 0, 0.1])
    for _ in range(8):  # one spot, many times: no spread
        check.add(
            p,
            {
                n: SimpleNamespace(x=c.project(p)[0] + 30, y=c.project(p)[1])
                for n, c in CAMS.items()
            },
        )
    assert check.turns == {} and check.corrected == {}
    check.add([np.nan, 0, 0], {"base": SimpleNamespace(x=1.0, y=2.0)})
    check.add(
        p, {"base": SimpleNamespace(x="left", y=None), "elsewhere": SimpleNamespace(x=1, y=2)}
    )
    check.add(p, None)
    assert len(check.points["base"]) == 8 and "elsewhere" not in check.points


def test_the_loop_finds_the_hole_through_bumped_cameras():
    """Both cameras turned 3 degrees: the target they triangulate with their calibration is
    centimetres off, and the loop jams beside the hole; with the check, the held object's
    pixels correct the cameras and the loop finishes."""
    rng = np.random.default_rng(5)
    truth = {n: _bump(c, 3.0, rng)[0] for n, c in CAMS.items()}

    results = {}
    for cams in (None, CAMS):
        robot = HoleRobot(start_pose(np.random.default_rng(21)))
        g = goal_tool_pose()
        prior = type(g)(g.position + np.array([0.008, 0.004, 0.0]), g.quaternion)
        # the gate that sets a far visual goal aside, or the search around the prior, would
        # rescue the uncorrected loop
        cfg = dataclasses.replace(
            GuideConfig(), max_steps=30, vision_gate_sigma=0.0, search_prior_radius_m=0.0
        )
        ctl = GuidanceController(
            robot, Bumped(robot, truth), fake_promp(), dict, "fake", cfg=cfg, goal_prior=prior,
            centre_in_tool=CENTRE_IN_TOOL, rng=0, cameras=cams,
        )  # fmt: skip
        res = ctl.run()
        results[cams is not None] = (res.status, is_done(robot), res.cameras)
    assert results[False][:2] == (Status.FAILURE, False)
    assert results[True][:2] == (Status.SUCCESS, True)
    assert results[True][2]["corrected"] == ["base", "side"]


def test_claims_not_believed_on_the_approach_still_feed_the_check():
    """An estimator that claims success all the way (the plier over its strip), with poses:
    the claims not believed on the approach are the check's pairs too, so the cameras are
    corrected and the claim is believed only at the true goal, not beside the hole."""
    rng = np.random.default_rng(5)
    truth = {n: _bump(c, 3.0, rng)[0] for n, c in CAMS.items()}
    robot = HoleRobot(start_pose(np.random.default_rng(21)))
    g = goal_tool_pose()
    prior = type(g)(g.position + np.array([0.008, 0.004, 0.0]), g.quaternion)
    cfg = dataclasses.replace(GuideConfig(), max_steps=30, vision_gate_sigma=0.0)
    ctl = GuidanceController(
        robot, Bumped(robot, truth, claims=True), fake_promp(), dict, "fake", cfg=cfg,
        goal_prior=prior, centre_in_tool=CENTRE_IN_TOOL, rng=0, cameras=CAMS,
    )  # fmt: skip
    res = ctl.run()
    assert res.cameras["corrected"] == ["base", "side"]
    assert "in_progress" not in [r.status for r in res.records]  # every look was a claim
    assert (res.status, is_done(robot)) == (Status.SUCCESS, True)


def test_the_loop_registers_its_first_view_and_ignores_a_biased_held_object():
    """Both cameras turned 3 degrees and the estimator's held object 20 px off in both (its
    bias): corrected by the held object, the cameras put the target beside the hole and the
    loop fails (no search); registered against views taken with the calibration, they are
    corrected by the static scene and the loop finishes."""
    rng = np.random.default_rng(5)
    turns = {n: _bump(c, 3.0, rng)[1] for n, c in CAMS.items()}
    truth = {n: rotated(c, turns[n]) for n, c in CAMS.items()}
    refs = {n: [_scene(np.random.default_rng(40 + i))] for i, n in enumerate(CAMS)}
    views = {n: _turned_view(CAMS[n], refs[n][0], turns[n]) for n in CAMS}
    results = {}
    for use_refs in (False, True):
        robot = HoleRobot(start_pose(np.random.default_rng(21)))
        g = goal_tool_pose()
        prior = type(g)(g.position + np.array([0.008, 0.004, 0.0]), g.quaternion)
        cfg = dataclasses.replace(
            GuideConfig(), max_steps=30, vision_gate_sigma=0.0, search_radius_m=0.0,
            search_prior_radius_m=0.0,
        )  # fmt: skip
        ctl = GuidanceController(
            robot, Bumped(robot, truth, bias_px=20.0), fake_promp(), lambda: views, "fake",
            cfg=cfg, goal_prior=prior, centre_in_tool=CENTRE_IN_TOOL, rng=0, cameras=CAMS,
            reference_views=refs if use_refs else None,
        )  # fmt: skip
        res = ctl.run()
        results[use_refs] = (res.status, is_done(robot), res.cameras)
    assert results[False][:2] == (Status.FAILURE, False)
    assert results[False][2]["registered"] == {}
    assert results[True][:2] == (Status.SUCCESS, True)
    assert sorted(results[True][2]["registered"]) == ["base", "side"]
    assert results[True][2]["corrected"] == ["base", "side"]
    assert all(abs(t - 3.0) < 0.1 for t in results[True][2]["turn_deg"].values())


class Bumped:
    """Sees through the bumped cameras ``truth``, triangulates with the calibrated ones;
    with ``claims``, every status is a success claim with the poses; ``bias_px`` moves the
    held object's pixels right in every camera."""

    def __init__(self, robot, truth, claims=False, bias_px=0.0):
        self.robot, self.truth, self.claims, self.bias = robot, truth, claims, bias_px

    def assess(self, frames, task=None):
        obj = centre_of(self.robot.end_effector_pose())
        if is_done(self.robot):
            return TaskStatus(Status.SUCCESS, 0.95, "fake")
        shift = (self.bias, 0.0)
        o = {n: Pose2D(*np.add(c.project(obj), shift), 0.0) for n, c in self.truth.items()}
        t = {n: Pose2D(*c.project(FAKE_TARGET), 0.0) for n, c in self.truth.items()}
        uv = np.stack([[o[n].xy, t[n].xy] for n in CAMS])
        pts = triangulate(list(CAMS.values()), uv)
        status = Status.SUCCESS if self.claims else Status.IN_PROGRESS
        return TaskStatus(
            status, 0.9, "fake", o, t, pts[0] - pts[1],
            object_position=pts[0], target_position=pts[1],
        )  # fmt: skip


class OneCamera:
    """Sees the object in both cameras and the target in ``base`` only: no triangulated
    target position, as when clutter hides the target from one view."""

    def __init__(self, robot):
        self.robot = robot

    def assess(self, frames, task=None):
        if is_done(self.robot):
            return TaskStatus(Status.SUCCESS, 0.95, "fake")
        obj = centre_of(self.robot.end_effector_pose())
        o = {n: Pose2D(*c.project(obj), 0.0) for n, c in CAMS.items()}
        t = {"base": Pose2D(*CAMS["base"].project(FAKE_TARGET), 0.0)}
        return TaskStatus(Status.IN_PROGRESS, 0.9, "fake", o, t, None)


@pytest.mark.parametrize("one_camera", [True, False])
def test_a_target_one_camera_sees_is_placed_at_the_height_the_prior_implies(one_camera):
    start = start_pose(np.random.default_rng(21))
    robot = HoleRobot(start)
    g = goal_tool_pose()
    prior = type(g)(g.position + np.array([0.006, -0.004, 0.001]), g.quaternion)
    cfg = dataclasses.replace(GuideConfig(), max_steps=30, one_camera_target=one_camera)
    ctl = GuidanceController(
        robot, OneCamera(robot), fake_promp(), dict, "fake", cfg=cfg, goal_prior=prior,
        centre_in_tool=CENTRE_IN_TOOL, rng=0, cameras=CAMS,
    )  # fmt: skip
    res = ctl.run()
    if one_camera:
        assert (res.status, is_done(robot)) == (Status.SUCCESS, True)
        first = res.records[0]  # the look from the start, before any move
        assert first.observation == "used"
        placed = centre_of(start) - np.asarray(first.relative_position)
        # the prior's height is 1 mm off: the target lands within a few mm of the truth
        assert np.linalg.norm(placed - FAKE_TARGET) < 0.003
    else:  # nothing it can use: it holds, never moves, and gives up
        assert res.status == Status.FAILURE and not is_done(robot)
        assert {r.action for r in res.records} <= {"observe", "hold"}


def _scene(rng, w=400, h=320) -> np.ndarray:
    """A textured view (blobs of colour at several scales): what a table cloth gives SIFT."""
    import cv2

    img = np.zeros((h, w, 3), np.float32)
    for scale in (3, 9, 27):
        noise = rng.uniform(0, 255, (h // scale + 2, w // scale + 2, 3)).astype(np.float32)
        img += cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC) / 3
    return np.clip(img, 0, 255).astype(np.uint8)


def _turned_view(cam, img, rot) -> np.ndarray:
    """What ``cam`` turned by ``rot`` sees of a scene ``img`` showed: a homography."""
    import cv2

    K = np.asarray(cam.K, float)
    H = K @ rot.as_matrix() @ np.linalg.inv(K)
    return cv2.warpPerspective(img, H, (cam.width, cam.height), borderMode=cv2.BORDER_REFLECT)


@pytest.mark.parametrize("seed", range(3))
def test_the_turn_of_a_camera_is_found_from_its_view_of_the_static_scene(seed):
    rng = np.random.default_rng(seed)
    cam = CAMS["side"]
    rot = _bump(cam, rng.uniform(2.0, 4.0), rng)[1]
    ref = _scene(rng)
    now = _turned_view(cam, ref, rot)
    now[100:220, 150:260] = _scene(rng)[:120, :110]  # an arm and an object that moved
    now = np.clip(now + rng.normal(0, 3, now.shape), 0, 255).astype(np.uint8)
    est, n = view_turn(cam, ref, now)
    assert est is not None and n >= 100
    assert math.degrees((est * rot.inv()).magnitude()) < 0.05
    assert image_shift(cam, est * rot.inv()) < 0.3  # pixels


def test_a_registered_camera_is_judged_by_its_view_not_by_the_held_object():
    """The side camera turned 3 degrees, the base not: registration corrects the side only;
    the held object's pixels, 20 px off in both (the estimator's bias, over the 15 px gate),
    no longer turn either camera; the target lands where it is."""
    rng = np.random.default_rng(11)
    rot = _bump(CAMS["side"], 3.0, rng)[1]
    truth = {"base": CAMS["base"], "side": rotated(CAMS["side"], rot)}
    refs = {n: [_scene(np.random.default_rng(i))] for i, n in enumerate(CAMS)}
    views = {
        "base": refs["base"][0].copy(),
        "side": _turned_view(CAMS["side"], refs["side"][0], rot),
    }
    check = CameraCheck(CAMS)
    check.register(views, refs)
    assert sorted(check.registered) == ["base", "side"]
    assert sorted(check.corrected) == ["side"] and check.shifts["base"] < 0.5
    for p in _approach(rng, 12):
        check.add(
            p,
            {
                n: SimpleNamespace(x=c.project(p)[0] + 20, y=c.project(p)[1])
                for n, c in truth.items()
            },
        )
    assert sorted(check.corrected) == ["side"]
    seen = {
        n: SimpleNamespace(x=u, y=v)
        for n, (u, v) in ((n, c.project(TARGET)) for n, c in truth.items())
    }
    np.testing.assert_allclose(check.target_position(seen), TARGET, atol=1e-3)


def test_a_view_of_another_scene_leaves_the_camera_to_the_held_object():
    rng = np.random.default_rng(5)
    check = CameraCheck(CAMS)
    refs = {n: [_scene(rng)] for n in CAMS}
    check.register({n: _scene(rng) for n in CAMS}, refs)  # nothing in common
    assert check.registered == {} and check.corrected == {}
    assert view_turn(CAMS["base"], np.zeros((320, 400), np.uint8), _scene(rng)) == (None, 0)
    truth = {n: _bump(c, 3.0, rng)[0] for n, c in CAMS.items()}
    for p in _approach(rng, 10):
        check.add(
            p,
            {
                n: SimpleNamespace(x=u, y=v)
                for n, (u, v) in ((n, c.project(p)) for n, c in truth.items())
            },
        )
    assert sorted(check.corrected) == ["base", "side"]


def test_reference_views_are_the_demonstrations_first_frames(tmp_path):
    from taskverify.control.trials import reference_views
    from taskverify.dataset import Workspace

    from ..extraction.synthetic import make_recording

    make_recording(tmp_path, frames=3, success=0)
    ws = Workspace(tmp_path)
    views = reference_views(ws, "insertion", 3)
    assert sorted(views) == ["base", "side"] and all(len(v) == 1 for v in views.values())
    assert all(isinstance(v[0], ViewFeatures) for v in views.values())
    assert reference_views(ws, "insertion", 0) == {}
    assert reference_views(ws, "toolbox", 3) == {}  # nothing recorded


class BiasedTarget:
    """Calibrated cameras; the regressed target 15 px right in every camera, the detector's
    target box centred on it (a biased regression beside an unbiased box)."""

    def __init__(self, robot, bias_px=15.0, boxes=("base", "side")):
        self.robot, self.bias_px, self.boxes = robot, bias_px, boxes

    def assess(self, frames, task=None):
        from taskverify.types import Detection

        if is_done(self.robot):
            return TaskStatus(Status.SUCCESS, 0.95, "fake")
        obj = centre_of(self.robot.end_effector_pose())
        o = {n: Pose2D(*c.project(obj), 0.0) for n, c in CAMS.items()}
        t = {
            n: Pose2D(*np.add(c.project(FAKE_TARGET), (self.bias_px, 0.0)), 0.0)
            for n, c in CAMS.items()
        }
        dets = {}
        for n, c in ((n, CAMS[n]) for n in self.boxes):
            u, v = c.project(FAKE_TARGET)
            dets[n] = [
                Detection("fake", "object", [0, 0, 5, 5], 0.99),  # not the target's
                Detection("fake", "target", [u - 20, v - 9, u + 20, v + 9], 0.9),
            ]
        uv = np.stack([[o[n].xy, t[n].xy] for n in CAMS])
        pts = triangulate(list(CAMS.values()), uv)
        return TaskStatus(
            Status.IN_PROGRESS, 0.9, "fake", o, t, pts[0] - pts[1], detections=dets,
            object_position=pts[0], target_position=pts[1],
        )  # fmt: skip


def _box_trial(point, **fake):
    """One trial of the BiasedTarget fake with ``target_point = point``: (status, done)."""
    robot = HoleRobot(start_pose(np.random.default_rng(21)))
    g = goal_tool_pose()
    prior = type(g)(g.position + np.array([0.008, 0.004, 0.0]), g.quaternion)
    cfg = dataclasses.replace(
        GuideConfig(), max_steps=30, vision_gate_sigma=0.0, search_radius_m=0.0,
        search_prior_radius_m=0.0, target_point=point,
    )  # fmt: skip
    ctl = GuidanceController(
        robot, BiasedTarget(robot, **fake), fake_promp(), dict, "fake", cfg=cfg,
        goal_prior=prior, centre_in_tool=CENTRE_IN_TOOL, rng=0, cameras=CAMS,
    )  # fmt: skip
    return ctl.run().status, is_done(robot)


def test_the_target_from_its_box_centre_when_the_regression_is_biased():
    assert _box_trial("regression") == (Status.FAILURE, False)
    assert _box_trial("box") == (Status.SUCCESS, True)


def test_a_camera_without_target_boxes_keeps_the_regression():
    # No detections at all, an unbiased regression: "box" steers as "regression" does.
    assert _box_trial("box", bias_px=0.0, boxes=()) == (Status.SUCCESS, True)
    # The 15-px-biased regression and no boxes: "box" cannot know better and misses too.
    assert _box_trial("box", boxes=()) == (Status.FAILURE, False)


def test_the_best_target_box_skips_malformed_detections():
    from taskverify.control.guidance import best_target_centre as _best_target_centre

    def d(label="target", score=0.5, box=(0, 0, 10, 20)):
        return SimpleNamespace(label=label, score=score, box=box)

    got = _best_target_centre([d(score=0.4), d(score=0.8, box=(10, 10, 30, 50)), d("object", 0.99)])
    np.testing.assert_allclose(got, [20.0, 30.0])
    # non-finite, wrongly shaped, unscored boxes and entries without fields are skipped
    bad = [
        d(score=0.99, box=(np.nan, 0, 1, 1)), d(score=0.99, box=(0, 0, 1)),
        d(score=np.nan), d(score="high"), SimpleNamespace(label="target"), None, 7,
    ]  # fmt: skip
    assert _best_target_centre(bad) is None
    np.testing.assert_allclose(_best_target_centre([*bad, d(score=0.1)]), [5.0, 10.0])
    assert _best_target_centre(None) is None and _best_target_centre(3) is None
