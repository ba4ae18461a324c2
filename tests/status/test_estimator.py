"""TaskStatusEstimator's logic with injected fake networks (the trained ones are tested in
the pipeline's end-to-end test)."""

import numpy as np
import pytest

from taskverify.errors import InputError
from taskverify.geometry import PinholeCamera
from taskverify.motion import ProMP
from taskverify.status import TaskStatusEstimator
from taskverify.tasks import load_task
from taskverify.types import Detection, Role, Status

CAMS = {
    "base": PinholeCamera.look_at("base", [1.0, -0.3, 0.6], [0.6, 0, 0.05]),
    "side": PinholeCamera.look_at("side", [0.7, 0.6, 0.5], [0.6, 0, 0.05]),
}
OBJ = np.array([0.62, 0.01, 0.12])
TGT = np.array([0.60, 0.00, 0.03])


def scene_detections(cam, success=0.0, with_object=True, with_target=True, task="insertion"):
    spec = load_task(task)
    out = []

    def box_at(p, half=12):
        u, v = CAMS[cam].project(p)
        return [u - half, v - half, u + half, v + half]

    if with_object:
        out.append(
            {"class_name": f"{task}/{spec.classes['object']}", "box": box_at(OBJ), "score": 0.9}
        )
    if with_target:
        out.append(
            {"class_name": f"{task}/{spec.classes['target']}", "box": box_at(TGT, 20), "score": 0.8}
        )
    if success:
        out.append(
            {
                "class_name": f"{task}/{spec.classes['success']}",
                "box": box_at(TGT, 25),
                "score": success,
            }
        )
    return out


def typed(dets):
    """The detector's typed detections of ``scene_detections``' dicts (a merged task's
    shared class is its object, as :func:`taskverify.models.detector.class_roles` says)."""
    out = []
    for d in dets:
        task, _, cls = d["class_name"].partition("/")
        spec = load_task(task)
        role = next(Role(r) for r, c in spec.classes.items() if c == cls)
        out.append(Detection(task, role, d["box"], d["score"]))
    return out


def box_center_regressor(frames, index, boxes, labels):
    assert len(index) == len(boxes) == len(labels) and set(index) <= set(range(len(frames)))
    b = np.asarray(boxes, float)
    return np.c_[(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2, np.zeros(len(b))]


def make(per_cam, promps=None, threshold=0.7, hides_object=None, **kw):
    specs = {t: load_task(t) for t in ("insertion", "toolbox", "plier_strip")}

    def detector(images):
        return [typed(per_cam[c]) for c in ("base", "side")][: len(images)]

    return TaskStatusEstimator(
        detector,
        box_center_regressor,
        specs,
        {t: CAMS for t in specs},
        promps,
        success_threshold=threshold,
        hides_object=hides_object,
        **kw,
    )


def frames():
    return {c: np.zeros((320, 400, 3), np.uint8) for c in ("base", "side")}


def test_in_progress_triangulates_relative_position():
    est = make({c: scene_detections(c) for c in CAMS})
    s = est.assess(frames())
    assert s.status is Status.IN_PROGRESS and s.task == "insertion"
    np.testing.assert_allclose(s.relative_position, OBJ - TGT, atol=1e-6)
    assert set(s.object_pose) == {"base", "side"}
    assert s.confidence == pytest.approx(0.8)


def test_each_part_is_placed_in_3d_the_target_even_without_the_object():
    s = make({c: scene_detections(c) for c in CAMS}).assess(frames())
    np.testing.assert_allclose(s.object_position, OBJ, atol=1e-6)
    np.testing.assert_allclose(s.target_position, TGT, atol=1e-6)
    d = s.to_dict()
    np.testing.assert_allclose(d["target_position"], TGT, atol=1e-6)
    est = make({c: scene_detections(c, with_object=False) for c in CAMS})
    est.static_target = True  # as in guidance: the target alone is regressed and remembered
    alone = est.assess(frames())
    assert alone.status is Status.UNKNOWN and alone.object_position is None
    np.testing.assert_allclose(alone.target_position, TGT, atol=1e-6)
    one = make({"base": scene_detections("base"), "side": scene_detections("side", 0.0, False)})
    s = one.assess(frames())
    assert s.object_position is None and s.target_position is None  # two cameras needed


def test_success_is_fused_over_cameras():
    both = make({c: scene_detections(c, success=0.9) for c in CAMS})
    assert both.assess(frames()).status is Status.SUCCESS
    one = make({"base": scene_detections("base", success=0.9), "side": scene_detections("side")})
    s = one.assess(frames())  # mean of 0.9 and 0 is below 0.7
    assert s.status is Status.IN_PROGRESS


def test_a_separate_object_contradicts_a_success_that_hides_it():
    # insertion: the object (0.9 in scene_detections) is seen beside a success of 0.8
    seen = {c: scene_detections(c, success=0.8) for c in CAMS}
    assert make(seen, threshold=0.5).assess(frames()).status is Status.SUCCESS
    doubted = make(seen, threshold=0.5, hides_object={"insertion": True}).assess(frames())
    assert doubted.status is Status.IN_PROGRESS  # min(0.8, 1 - 0.9) = 0.1
    hidden = {c: scene_detections(c, success=0.8, with_object=False) for c in CAMS}
    s = make(hidden, threshold=0.5, hides_object={"insertion": True}).assess(frames())
    assert s.status is Status.SUCCESS and s.confidence == pytest.approx(0.8)
    weak = {c: scene_detections(c, success=0.8) for c in CAMS}
    for dets in weak.values():
        dets[0]["score"] = 0.6  # an unsure object: min(0.8, 1 - 0.6)
    s = make(weak, threshold=0.5, hides_object={"insertion": True}).assess(frames())
    assert s.status is Status.IN_PROGRESS
    s = make(weak, threshold=0.35, hides_object={"insertion": True}).assess(frames())
    assert s.status is Status.SUCCESS and s.confidence == pytest.approx(0.4)


def test_the_hidden_object_rule_is_not_applied_to_merged_classes():
    # toolbox: object and target are one class, always detected; the rule would never pass
    per_cam = {c: scene_detections(c, success=0.8, task="toolbox") for c in CAMS}
    est = make(per_cam, threshold=0.5, hides_object={"toolbox": True})
    assert est.assess(frames(), task="toolbox").status is Status.SUCCESS


def test_unknown_when_target_missing_everywhere():
    est = make({c: scene_detections(c, with_target=False) for c in CAMS})
    s = est.assess(frames())
    assert s.status is Status.UNKNOWN and s.confidence == 0.0
    est = make({c: [] for c in CAMS})
    assert est.assess(frames()).status is Status.UNKNOWN


def test_one_camera_gives_poses_but_no_3d():
    est = make(
        {"base": scene_detections("base"), "side": scene_detections("side", with_object=False)}
    )
    s = est.assess(frames())
    assert s.status is Status.IN_PROGRESS and s.relative_position is None
    assert set(s.object_pose) == {"base"}


def test_phase_from_promp():
    k = np.linspace(0, 1, 50)[:, None]
    demos = [
        np.hstack([0.02 * (1 - k) + e, 0.01 * (1 - k), 0.1 * (1 - k) + 0.01])
        for e in (0.0, 0.001, -0.001)
    ]
    promp = ProMP(3, n_basis=8).fit(demos)
    est = make({c: scene_detections(c) for c in CAMS}, promps={"insertion": promp})
    s = est.assess(frames())
    expected = promp.estimate_phase(OBJ - TGT)
    assert s.phase == pytest.approx(float(np.clip(expected, 0, 1)), abs=1e-6)


def descending_promp(goal, drop=0.1):
    """A ProMP of demonstrations that come straight down onto ``goal`` (relative, metres)."""
    k = np.linspace(0, 1, 40)[:, None]
    demos = [
        np.asarray(goal, float) + np.hstack([0 * k + e, 0 * k - e, drop * (1 - k) ** 2])
        for e in (0.0, 0.001, -0.001)
    ]
    return ProMP(3, n_basis=8).fit(demos)


def test_a_success_claim_short_of_the_goal_along_the_approach_is_not_believed():
    # plier_strip: depth tolerance 8 mm; the object is seen 20 mm above the learned goal
    seen = {c: scene_detections(c, success=0.9, task="plier_strip") for c in CAMS}
    above = {"plier_strip": descending_promp(OBJ - TGT - [0, 0, 0.02])}
    s = make(seen, promps=above).assess(frames(), task="plier_strip")
    assert s.status is Status.IN_PROGRESS
    np.testing.assert_allclose(s.relative_position, OBJ - TGT, atol=1e-6)
    assert s.phase is not None and s.phase < 1.0
    near = {"plier_strip": descending_promp(OBJ - TGT - [0, 0, 0.005])}
    assert make(seen, promps=near).assess(frames(), task="plier_strip").status is Status.SUCCESS
    # beside the goal (across the approach) is not "short of it": the gate measures depth
    beside = {"plier_strip": descending_promp(OBJ - TGT - [0.03, 0, 0])}
    s = make(seen, promps=beside).assess(frames(), task="plier_strip")
    assert s.status is Status.SUCCESS
    # past the goal (pressed lower than the demonstrations went) is not short of it either
    below = {"plier_strip": descending_promp(OBJ - TGT + [0, 0, 0.02])}
    s = make(seen, promps=below).assess(frames(), task="plier_strip")
    assert s.status is Status.SUCCESS
    off = make(seen, promps=above, approach_gate=False).assess(frames(), task="plier_strip")
    assert off.status is Status.SUCCESS
    # without the object in two cameras there is no height to doubt the claim with
    alone = {
        "base": scene_detections("base", success=0.9, task="plier_strip"),
        "side": scene_detections("side", success=0.9, with_object=False, task="plier_strip"),
    }
    s = make(alone, promps=above).assess(frames(), task="plier_strip")
    assert s.status is Status.SUCCESS and s.relative_position is None


def test_a_task_that_hides_its_object_does_not_hold_its_object_seen_at_the_goal_against_it():
    seen = {c: scene_detections(c, success=0.8) for c in CAMS}  # the object at 0.9 too
    kw = {"threshold": 0.5, "hides_object": {"insertion": True}}
    # no learned goal: the object seen beside the success contradicts it, min(0.8, 0.1)
    assert make(seen, **kw).assess(frames()).status is Status.IN_PROGRESS
    # seen where the demonstrations finished, the object is what sticks out of the target
    at_goal = {"insertion": descending_promp(OBJ - TGT)}
    s = make(seen, promps=at_goal, **kw).assess(frames())
    assert s.status is Status.SUCCESS and s.confidence == pytest.approx(0.8)
    assert make(seen, promps=at_goal, approach_gate=False, **kw).assess(frames()).status is (
        Status.IN_PROGRESS
    )
    # 10 cm past or beside the goal is not at it (a misplaced triangulation): the rule holds
    for off in ([0, 0, 0.1], [0.1, 0, 0]):
        past = {"insertion": descending_promp(OBJ - TGT + off)}
        assert make(seen, promps=past, **kw).assess(frames()).status is Status.IN_PROGRESS
    # 5 cm short of the goal: the hidden-object rule alone, the approach gate is not used
    for dets in seen.values():
        dets[0]["score"] = 0.35  # an unsure object: min(0.8, 1 - 0.35) = 0.65 passes
    above = {"insertion": descending_promp(OBJ - TGT - [0, 0, 0.05])}
    s = make(seen, promps=above, detection_threshold=0.3, **kw).assess(frames())
    assert s.status is Status.SUCCESS and s.confidence == pytest.approx(0.65)
    s = make(seen, promps=above, detection_threshold=0.3, threshold=0.5).assess(frames())
    assert s.status is Status.IN_PROGRESS  # where it does not hide the object, the gate acts
    # the object in one camera only: no 3-D position, the hidden-object rule alone
    one = {
        "base": scene_detections("base", success=0.8),
        "side": scene_detections("side", success=0.8, with_object=False),
    }
    s = make(one, promps=at_goal, **kw).assess(frames())
    assert s.relative_position is None and s.confidence == pytest.approx(min(0.8, 1 - 0.45))


def test_approach_axis_of_a_promp_that_does_not_move_at_the_end_is_none():
    from taskverify.status.estimator import approach_axis

    k = np.linspace(0, 1, 40)[:, None]
    still = [np.hstack([0 * k + e, 0 * k, 0 * k + 0.01]) for e in (0.0, 0.001, -0.001)]
    assert approach_axis(ProMP(3, n_basis=8).fit(still)) is None
    goal, direction, spread = approach_axis(descending_promp([0.0, 0.0, 0.01]))
    np.testing.assert_allclose(goal, [0, 0, 0.01], atol=2e-3)
    np.testing.assert_allclose(direction, [0, 0, -1], atol=0.05)
    assert spread < 0.002  # the three demonstrations end 1 mm apart, across the approach


def test_the_goals_spread_along_the_approach_widens_the_gate():
    # demonstrations whose ends differ by 3 cm in height: a claim 2 cm short is believed
    k = np.linspace(0, 1, 40)[:, None]
    goal = OBJ - TGT - [0, 0, 0.02]
    demos = [goal + np.hstack([0 * k, 0 * k, 0.1 * (1 - k) ** 2 + e]) for e in (-0.03, 0, 0.03)]
    wide = {"plier_strip": ProMP(3, n_basis=8).fit(demos)}
    seen = {c: scene_detections(c, success=0.9, task="plier_strip") for c in CAMS}
    assert make(seen, promps=wide).assess(frames(), task="plier_strip").status is Status.SUCCESS
    narrow = {"plier_strip": descending_promp(goal)}
    s = make(seen, promps=narrow).assess(frames(), task="plier_strip")
    assert s.status is Status.IN_PROGRESS


def test_merged_classes_pick_the_higher_part_as_object():
    spec = load_task("toolbox")
    cname = f"toolbox/{spec.classes['object']}"

    def dets(cam):
        u, v = CAMS[cam].project(OBJ)
        a, b = CAMS[cam].project(TGT)
        return [
            {"class_name": cname, "box": [a - 20, b - 10, a + 20, b + 10], "score": 0.95},
            {"class_name": cname, "box": [u - 20, v - 10, u + 20, v + 10], "score": 0.9},
        ]

    est = make({c: dets(c) for c in CAMS})
    s = est.assess(frames(), task="toolbox")
    np.testing.assert_allclose(s.relative_position, OBJ - TGT, atol=1e-6)


def test_bad_frames():
    est = make({c: scene_detections(c) for c in CAMS})
    with pytest.raises(InputError, match="unknown camera"):
        est.assess({"top": np.zeros((320, 400, 3), np.uint8)})
    with pytest.raises(InputError, match="400 x 320"):
        est.assess({"base": np.zeros((100, 100, 3), np.uint8)})
    with pytest.raises(InputError, match="uint8"):
        est.assess({"base": np.zeros((320, 400, 3), np.float32)})
    with pytest.raises(InputError, match="unknown task"):
        est.assess(frames(), task="welding")


def test_load_refuses_a_folder_that_is_not_a_model(tmp_path):
    with pytest.raises(InputError, match="model folder not found"):
        TaskStatusEstimator.load(tmp_path / "none")
    with pytest.raises(InputError, match="estimator.json: missing"):
        TaskStatusEstimator.load(tmp_path)
    (tmp_path / "estimator.json").write_text('{"version": 1, "tasks": ["insertion"]')
    with pytest.raises(InputError, match="truncated"):
        TaskStatusEstimator.load(tmp_path)


def test_static_target_is_remembered_while_hidden_and_forgotten_on_reset():
    seen = {c: scene_detections(c) for c in CAMS}
    hidden = {c: scene_detections(c, with_target=False) for c in CAMS}
    current = dict(seen)
    specs = {"insertion": load_task("insertion")}

    def detector(images):
        return [typed(current[c]) for c in ("base", "side")][: len(images)]

    est = TaskStatusEstimator(
        detector, box_center_regressor, specs, {"insertion": CAMS}, static_target=True
    )
    assert est.assess(frames(), task="insertion").status is Status.IN_PROGRESS
    current.update(hidden)  # the arm hides the target in both cameras
    s = est.assess(frames(), task="insertion")
    assert s.status is Status.IN_PROGRESS
    np.testing.assert_allclose(s.relative_position, OBJ - TGT, atol=1e-6)
    est.reset()
    assert est.assess(frames(), task="insertion").status is Status.UNKNOWN
    # Without the memory a hidden target is unknown at once.
    plain = TaskStatusEstimator(detector, box_center_regressor, specs, {"insertion": CAMS})
    assert plain.assess(frames(), task="insertion").status is Status.UNKNOWN


def test_static_target_median_rejects_one_bad_target_detection():
    current = {c: scene_detections(c) for c in CAMS}
    specs = {"insertion": load_task("insertion")}

    def detector(images):
        return [typed(current[c]) for c in ("base", "side")][: len(images)]

    est = TaskStatusEstimator(
        detector, box_center_regressor, specs, {"insertion": CAMS}, static_target=True
    )
    for _ in range(2):
        est.assess(frames(), task="insertion")
    wrong = [dict(d) for d in current["base"]]
    wrong[1]["box"] = [b + 40 for b in wrong[1]["box"]]  # the target box 40 px off, once
    current["base"] = wrong
    s = est.assess(frames(), task="insertion")
    np.testing.assert_allclose(s.relative_position, OBJ - TGT, atol=1e-6)


class FakeVerifier:
    """Answers ``p`` and records the crops it was given."""

    context, crop_size = 2.4, 32

    def __init__(self, p):
        self.p, self.seen = p, []

    def probability(self, task, crops):
        self.seen.append(len(crops))
        return None if not crops else self.p


def test_the_verifier_judges_success_from_a_crop_per_camera_that_sees_the_target():
    v = FakeVerifier(0.9)
    est = make(
        {c: scene_detections(c, success=0.95) for c in CAMS}, verifier=v, approach_gate=False
    )
    s = est.assess(frames())
    assert s.status is Status.SUCCESS and s.success_probability == 0.9
    assert v.seen == [2]
    # the success class alone no longer decides: a confident one is overruled
    v.p = 0.2
    s = est.assess(frames())
    assert s.status is Status.IN_PROGRESS and s.success_probability == 0.2
    # one camera without the target: judged from the other one's crop
    per_cam = {
        "base": scene_detections("base", with_target=False),
        "side": scene_detections("side"),
    }
    est = make(per_cam, verifier=v, approach_gate=False)
    est.assess(frames())
    assert v.seen[-1] == 1


def test_an_undetected_target_is_unknown_never_a_confident_answer():
    v = FakeVerifier(0.99)
    per_cam = {c: scene_detections(c, with_target=False) for c in CAMS}
    s = make(per_cam, verifier=v).assess(frames())
    assert s.status is Status.UNKNOWN and s.success_probability is None and s.confidence == 0.0
    assert v.seen == [0]


def test_a_frame_is_prepared_once_and_every_cameras_boxes_regressed_in_one_call():
    specs = {"insertion": load_task("insertion")}
    seen = {c: scene_detections(c) for c in CAMS}
    prepared, detected, regressed = [], [], []

    def prepare(images):
        prepared.append(len(images))
        return [("tensor", i) for i in range(len(images))]

    def detector(tensors):
        detected.append(tensors)
        return [typed(seen[c]) for c in ("base", "side")]

    def regressor(tensors, index, boxes, labels):
        regressed.append((tensors, list(index), list(labels)))
        return box_center_regressor(tensors, index, boxes, labels)

    est = TaskStatusEstimator(detector, regressor, specs, {"insertion": CAMS}, prepare=prepare)
    s = est.assess(frames())
    assert s.status is Status.IN_PROGRESS
    assert prepared == [2] and len(detected) == 1 and len(regressed) == 1
    tensors, index, labels = regressed[0]
    assert tensors is detected[0]  # the one tensor per frame, shared by both networks
    assert index == [0, 0, 1, 1] and labels == [1, 2, 1, 2]  # object, target per camera
    assert all(d.label in (Role.OBJECT, Role.TARGET) for d in s.detections["base"])
    assert s.detections["base"][0].pose is not None


def test_class_names_number_the_regressors_labels():
    specs = {"insertion": load_task("insertion")}
    names = ["other/x", "insertion/peg_in_hole", "insertion/hole", "insertion/peg"]
    labels = []

    def regressor(tensors, index, boxes, labels_):
        labels.extend(labels_)
        return box_center_regressor(tensors, index, boxes, labels_)

    est = TaskStatusEstimator(
        lambda t: [typed(scene_detections(c)) for c in ("base", "side")],
        regressor,
        specs,
        {"insertion": CAMS},
        class_names=names,
    )
    est.assess(frames())
    assert labels == [4, 3, 4, 3]
    with pytest.raises(InputError, match="no network class"):
        TaskStatusEstimator(None, None, specs, {"insertion": CAMS}, class_names=names[:2])
